"""The full cell map of a walker, against scipy one cell at a time, in the same run.

    python benchmarks/cellmap.py [CONFIG] [--scipy-cells 8] [--seed 0] [--set k=v ...]
                                 [--scipy-methods RK23,RK45] [--skip-scipy] [--json]

CONFIG defaults to the bundled flat-foot walker (configs/flatfoot.toml: the
study's 2560-cell grid); configs/kneed.toml is the kneed walker on the same grid
(the scipy baseline exists for the flat-foot walker only). jaxwalk runs the whole grid with `jaxwalk.cellmap` on
all local devices (one per CPU core); the figures are its wall time (compilation
apart, and with it), cells per second, nanoseconds per cell-step (wall time over
all integration steps of all cells, accepted and rejected) and the outcome counts.

Baseline, measured in the same run: the same walker written by hand in numpy
(benchmarks/flatfoot_reference.py) and integrated one cell at a time with scipy at
the same rtol, atol and largest step, the strategies applied after every step, on a
seeded random sample of `--scipy-cells` cells of the same grid, from the same
initial states. Two scipy methods by default: the pair of the config's solver
(RK23, Bogacki-Shampine 3(2), for bosh3; RK45, Dormand-Prince 5(4), for dopri5 and
tsit5) and scipy's default RK45, what a user of `solve_ivp` gets. Per-cell
figures, for each method:

- scipy seconds per cell on the sample, and per cell-step;
- the scipy time of the whole map, estimated as its cost per simulated second on
  the sample times the seconds all cells of the map simulated (the cells end at
  the same times in both: the end times of the sampled cells are printed side by
  side to back this);
- the ratio per cell: that estimate over jaxwalk's wall time, with and without
  compilation.

The outcomes of the sampled cells are compared between the two.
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
    ap.add_argument("config", nargs="?", default=os.path.join(HERE, "..", "configs",
                                                              "flatfoot.toml"))
    ap.add_argument("--scipy-cells", type=int, default=8, help="cells in the scipy sample")
    ap.add_argument("--seed", type=int, default=0, help="seed of the scipy sample")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--scipy-methods", default=None, metavar="M,M",
                    help="scipy methods of the baseline (RK45, RK23); default: the pair "
                         "of the config's solver (RK23 for bosh3, RK45 for dopri5 and "
                         "tsit5) and scipy's default RK45")
    ap.add_argument("--skip-scipy", action="store_true", help="jaxwalk figures only")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    n_cpu = os.cpu_count() or 1
    jax.config.update("jax_num_cpu_devices", n_cpu)
    import numpy as np

    import jaxwalk as jw
    from jaxwalk._cellmap import grid_states, parse_grid, stderr_progress

    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    cfg = jw.load_config(args.config, args.set)
    o = cfg.options
    pair = {"bosh3": "RK23"}.get(o.solver, "RK45")
    methods = (args.scipy_methods.split(",") if args.scipy_methods
               else list(dict.fromkeys([pair, "RK45"])))
    for m in methods:
        if m not in ("RK45", "RK23"):
            sys.exit(f"--scipy-methods: {m!r} is not one of RK45, RK23")
    axes = parse_grid(cfg)
    _, ys = grid_states(cfg, axes)
    n = len(ys)
    n_dev = len(jax.local_devices())
    log(f"{cfg.walker.name}: {n} cells, {n_dev} devices ({jax.default_backend()}), "
        f"{n_cpu} cores")

    t0 = time.perf_counter()
    cm = jw.cellmap(cfg, progress=stderr_progress(n))
    total_s = time.perf_counter() - t0
    steps = cm.integration_steps.ravel().astype(np.int64)
    outcome = cm.outcome.ravel()
    figures = dict(
        walker=cfg.walker.name, cells=n, devices=n_dev, cores=n_cpu,
        solver=o.solver, rtol=o.rtol, atol=o.atol, dt_max=o.dt_max,
        wall_s=cm.wall_s, compile_s=cm.compile_s, total_s=total_s,
        cells_per_s=n / cm.wall_s, ns_per_cell_step=cm.wall_s / steps.sum() * 1e9,
        integration_steps=int(steps.sum()), simulated_s=float(cm.t_end.sum()),
        outcomes=cm.outcome_counts(), gaits=len(cm.gaits),
    )

    if not args.skip_scipy and cfg.walker.name != "flatfoot":
        log(f"no hand-written scipy reference of the {cfg.walker.name} walker: jaxwalk "
            "figures only")
    if not args.skip_scipy and cfg.walker.name == "flatfoot":
        import flatfoot_reference as ref

        ff = ref.FlatFoot(cfg.params, o)
        rng = np.random.default_rng(args.seed)
        sample = np.sort(rng.choice(n, size=min(args.scipy_cells, n), replace=False))
        t_end = cm.t_end.ravel()
        figures["scipy"] = {}
        for method in methods:
            rows = []
            for k, i in enumerate(sample):
                t = time.perf_counter()
                oc, n_steps, n_iter, t_sc, speed = ff.rollout(ys[i], scipy_method=method)
                dt = time.perf_counter() - t
                rows.append(dict(cell=int(i), scipy_s=dt, scipy_steps=n_iter,
                                 jaxwalk_steps=int(steps[i]),
                                 scipy_outcome=jw.OUTCOME_NAMES[oc],
                                 jaxwalk_outcome=jw.OUTCOME_NAMES[int(outcome[i])],
                                 scipy_t_end=t_sc, jaxwalk_t_end=float(t_end[i])))
                log(f"scipy {method} cell {k + 1}/{len(sample)} (#{i}): "
                    f"{jw.OUTCOME_NAMES[oc]} after {t_sc:.2f} s simulated, {n_iter} steps, "
                    f"{dt:.1f} s")
            sc_s = sum(r["scipy_s"] for r in rows)
            sc_steps = sum(r["scipy_steps"] for r in rows)
            # The whole map by scipy: its cost per simulated second on the sample
            # times the seconds every cell of the map simulated (the methods may
            # differ in steps per second; the simulated time is the walker's).
            per_sim_s = sc_s / sum(r["scipy_t_end"] for r in rows)
            map_est = per_sim_s * float(t_end.sum())
            figures["scipy"][method] = dict(
                sample=rows, s_per_cell=sc_s / len(rows), ns_per_step=sc_s / sc_steps * 1e9,
                s_per_simulated_s=per_sim_s, map_estimate_s=map_est,
                ratio_per_cell=map_est / cm.wall_s,
                ratio_per_cell_with_compile=map_est / (cm.wall_s + cm.compile_s),
                outcome_agreement=sum(r["scipy_outcome"] == r["jaxwalk_outcome"]
                                      for r in rows),
            )

    f = figures
    print(f"{f['walker']} cell map: {f['cells']} cells on {f['devices']} devices "
          f"({f['cores']} cores); {f['solver']} rtol={f['rtol']:g} atol={f['atol']:g} "
          f"dt_max={f['dt_max']:g} s")
    print(f"  wall {f['wall_s']:.1f} s + compile {f['compile_s']:.1f} s "
          f"(= {f['wall_s'] + f['compile_s']:.1f} s; {f['total_s']:.1f} s with setup)")
    print(f"  {f['cells_per_s']:.1f} cells/s, {f['ns_per_cell_step']:.0f} ns per cell-step, "
          f"{f['integration_steps']} integration steps, {f['simulated_s']:.0f} s simulated")
    print(f"  outcomes {f['outcomes']}, {f['gaits']} distinct gaits")
    for method, sc in f.get("scipy", {}).items():
        print(f"scipy {method} one cell at a time, {len(sc['sample'])} random cells:")
        print(f"  {'cell':>6} {'scipy s':>8} {'scipy steps':>12} {'jaxwalk steps':>14} "
              f"{'scipy t_end':>12} {'jaxwalk t_end':>14} {'scipy outcome':>14} "
              f"{'jaxwalk outcome':>16}")
        for r in sc["sample"]:
            print(f"  {r['cell']:>6} {r['scipy_s']:>8.1f} {r['scipy_steps']:>12} "
                  f"{r['jaxwalk_steps']:>14} {r['scipy_t_end']:>12.4f} "
                  f"{r['jaxwalk_t_end']:>14.4f} {r['scipy_outcome']:>14} "
                  f"{r['jaxwalk_outcome']:>16}")
        print(f"  {sc['s_per_cell']:.1f} s per cell, {sc['ns_per_step']:.0f} ns per "
              f"cell-step; outcomes agree on {sc['outcome_agreement']}/{len(sc['sample'])}")
        print(f"  whole map by scipy {method} (estimated): {sc['map_estimate_s']:.0f} s")
        print(f"jaxwalk vs scipy {method} per cell: {sc['ratio_per_cell']:.0f}x "
              f"({sc['ratio_per_cell_with_compile']:.0f}x with compilation)")
    if args.json:
        print(json.dumps(f))


if __name__ == "__main__":
    main()
