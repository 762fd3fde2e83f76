"""Cost of compass-walker rollouts, against two baselines measured in the same run.

    python benchmarks/rollout.py [--t-sim 0.5] [--batches 1,256,2560] [--scipy-cells 8]

Workload: the compass walker of configs/compass.toml (Table II), integrated for
`--t-sim` simulated seconds from its periodic initial state with the leg rates
perturbed per cell (seeded), so that every cell walks: Dopri5, rtol = atol = 1e-5,
dt_max = 1e-4 s, the study's settings, with the event strategies after each step.

- jaxwalk: `jaxwalk.batched_rollout` over all local devices (one block per device)
  at each batch size; batch 1 is `jaxwalk.simulate`. Compile time apart.
- baseline (a): scipy's RK45 (the same Dormand-Prince pair) stepped one cell at a
  time in Python, on `--scipy-cells` of the cells (what a researcher writes today).
- baseline (b): the same equations, integrator, controller and strategies written
  out by hand and compiled with numba, a parallel loop over the cells (the speed
  limit of this CPU); see compass_reference.py.

Figures: nanoseconds per cell-step (wall time over the integration steps of all
cells, accepted and rejected) and the ratios; then the vector field alone at the
largest batch (`--vf-evals` evaluations per cell in a compiled loop, both
contacts on), in nanoseconds per evaluation for jaxwalk and numba, and the share
of a step (six evaluations) that it takes in each.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-sim", type=float, default=0.5, help="simulated seconds per cell")
    ap.add_argument("--batches", default="1,256,2560")
    ap.add_argument("--scipy-cells", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2, help="runs per figure (best kept)")
    ap.add_argument("--vf-evals", type=int, default=2000,
                    help="vector-field evaluations per cell for the per-evaluation figure")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()

    import jaxwalk as jw

    n_cpu = os.cpu_count() or 1
    # float64, one device per core, jaxwalk's CPU compiler options; no compile
    # cache, so that the compile figures are a first run's
    jw.configure(cpu_devices=n_cpu, cache_dir="")
    import compass_reference as ref
    import jax
    import jax.numpy as jnp
    import numpy as np

    cfg = jw.load_config(os.path.join(HERE, "..", "configs", "compass.toml"),
                         [f"integrate.t_max={args.t_sim}", "periodicity.stop_when_periodic=false"])
    o = cfg.options
    model = cfg.model()
    y0 = np.asarray(cfg.initial_state())
    batches = [int(b) for b in args.batches.split(",")]
    n_max = max(batches + [args.scipy_cells])
    rng = np.random.default_rng(0)
    cells = np.tile(y0, (n_max, 1))
    cells[:, 6:] += rng.normal(scale=0.05, size=(n_max, 2))
    n_dev = len(jax.local_devices())
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    log(f"{n_dev} devices ({jax.default_backend()}), {n_cpu} cores; t_sim = {args.t_sim} s")

    P = ref.params_vector(cfg.params)
    ropts = np.array([o.rtol, o.atol, o.dt_max, o.dt0, o.t_max, o.phase_timeout,
                      o.min_hip_height, o.n_check, o.eps_check, o.force_threshold,
                      o.max_steps], float)
    rows = []

    # numba: compile once on one cell, then time each batch.
    t0 = time.perf_counter()
    run_cells = ref.numba_kernels()
    stats = np.full((1, o.max_steps + 1, 3), np.nan)
    out = np.zeros((1, 4))
    run_cells(cells[:1], P, ropts, stats, out)
    numba_compile = time.perf_counter() - t0

    def numba_run(b):
        st = np.full((b, o.max_steps + 1, 3), np.nan)
        res = np.zeros((b, 4))
        best = np.inf
        for _ in range(args.repeats):
            t = time.perf_counter()
            run_cells(cells[:b], P, ropts, st, res)
            best = min(best, time.perf_counter() - t)
        return best, res

    for b in batches:
        jy = jnp.asarray(cells[:b])
        if b == 1:
            t = time.perf_counter()
            comp = jw.compile_simulate(model, jy[0], o)
            compile_s = time.perf_counter() - t

            def go():
                return jax.block_until_ready(comp(model, jy[0], o))
        else:
            block = -(-b // n_dev)
            timing = {}  # a first run: its compilation, apart from the timed runs
            jw.batched_rollout(model, jy, o, block=block, timing=timing)
            compile_s = timing["compile_s"]

            def go():
                return jw.batched_rollout(model, jy, o, block=block)
        best = np.inf
        for _ in range(args.repeats):
            t = time.perf_counter()
            r = go()
            best = min(best, time.perf_counter() - t)
        steps = int(np.sum(np.asarray(r.n_accepted) + np.asarray(r.n_rejected)))
        nb_s, nb_res = numba_run(b)
        nb_steps = int(nb_res[:, 2].sum())
        # Same integrator and controller: the step counts must agree closely.
        agree = abs(nb_steps - steps) / steps
        rows.append(dict(batch=b, jaxwalk_ns=best / steps * 1e9, numba_ns=nb_s / nb_steps * 1e9,
                         jaxwalk_compile_s=compile_s, steps_per_cell=steps / b,
                         step_count_mismatch=agree, jaxwalk_s=best, numba_s=nb_s))
        log(f"batch {b}: jaxwalk {best:.2f} s, numba {nb_s:.2f} s")

    # The vector field alone, at the largest batch: a compiled loop of evaluations
    # per cell (all contacts on) in each, so that a step's cost splits into its
    # evaluations and the rest (controller, events, records).
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    b = batches[-1]
    st = model.structure
    gates = jw.Gates.all_on(st)

    def evals(y, n):
        return jax.lax.fori_loop(
            0, n, lambda _, y: y + 1e-9 * jw.vector_field(model, y, gates), y)

    vf = jax.jit(jax.vmap(evals, in_axes=(0, None)))
    mesh = Mesh(np.array(jax.local_devices()), ("cells",))
    jy = jax.device_put(jnp.asarray(cells[:b]),
                        NamedSharding(mesh, PartitionSpec("cells" if b % n_dev == 0 else None)))
    jax.block_until_ready(vf(jy, 1))
    eval_cells = ref.numba_vector_field()
    gates_nb = np.ones(2)
    out_nb = np.empty((b, cells.shape[1]))
    eval_cells(cells[:b], gates_nb, P, 1, out_nb)
    jw_vf, nb_vf = np.inf, np.inf
    for _ in range(args.repeats):
        t = time.perf_counter()
        jax.block_until_ready(vf(jy, args.vf_evals))
        jw_vf = min(jw_vf, (time.perf_counter() - t) / (b * args.vf_evals) * 1e9)
        t = time.perf_counter()
        eval_cells(cells[:b], gates_nb, P, args.vf_evals, out_nb)
        nb_vf = min(nb_vf, (time.perf_counter() - t) / (b * args.vf_evals) * 1e9)
    log(f"vector field at batch {b}: jaxwalk {jw_vf:.0f} ns, numba {nb_vf:.0f} ns per evaluation")

    # scipy, one cell at a time.
    sc_steps, t = 0, time.perf_counter()
    for i in range(args.scipy_cells):
        st = np.full((o.max_steps + 1, 3), np.nan)
        sc_steps += ref.scipy_rollout(cells[i], P, ropts, st)[2]
    scipy_s = time.perf_counter() - t
    scipy_ns = scipy_s / sc_steps * 1e9

    print(f"compass walker, {args.t_sim} s simulated per cell, Dopri5 rtol=atol={o.rtol:g}, "
          f"dt_max={o.dt_max:g} s; {n_dev} devices, {n_cpu} cores")
    print(f"{'batch':>6} {'jaxwalk ns/cell-step':>21} {'numba ns/cell-step':>19} "
          f"{'jaxwalk/numba':>14} {'compile s':>10}")
    for r in rows:
        print(f"{r['batch']:>6} {r['jaxwalk_ns']:>21.0f} {r['numba_ns']:>19.0f} "
              f"{r['jaxwalk_ns'] / r['numba_ns']:>14.2f} {r['jaxwalk_compile_s']:>10.1f}")
    big = rows[-1]
    # Dormand-Prince with first-same-as-last: six new evaluations per step
    per_step = 6
    print(f"vector field alone at batch {b} (all contacts on, {args.vf_evals} evaluations "
          f"per cell): jaxwalk {jw_vf:.0f} ns, numba {nb_vf:.0f} ns per evaluation "
          f"({jw_vf / nb_vf:.2f}x)")
    print(f"a step is {per_step} evaluations: jaxwalk {per_step * jw_vf:.0f} of its "
          f"{big['jaxwalk_ns']:.0f} ns per cell-step "
          f"({per_step * jw_vf / big['jaxwalk_ns']:.0%}), numba {per_step * nb_vf:.0f} of "
          f"{big['numba_ns']:.0f} ns ({per_step * nb_vf / big['numba_ns']:.0%})")
    print(f"numba compile: {numba_compile:.1f} s")
    print(f"scipy RK45, one cell at a time ({args.scipy_cells} cells): {scipy_ns:.0f} ns/cell-step")
    print(f"jaxwalk at batch {big['batch']} vs scipy: {scipy_ns / big['jaxwalk_ns']:.0f}x faster "
          f"per cell-step; vs the compiled loop: {big['jaxwalk_ns'] / big['numba_ns']:.2f}x its cost")
    if args.json:
        print(json.dumps(dict(rows=rows, scipy_ns=scipy_ns, numba_compile_s=numba_compile,
                              vf_ns=dict(jaxwalk=jw_vf, numba=nb_vf, batch=b),
                              devices=n_dev, t_sim=args.t_sim)))


if __name__ == "__main__":
    main()
