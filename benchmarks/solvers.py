"""Fewer integration steps? diffrax's implicit and IMEX solvers against the
study's explicit one, on the walkers' contact phases.

    python benchmarks/solvers.py [CONFIG] [--cells N] [--t-sim T] [--seed S]
                                 [--solvers a,b,...] [--set k=v ...] [--json]

The contacts' damping (c_c delta^1.5 against a foot of about a kilogram) makes the
stance phases stiff, and at the study's settings (rtol = atol = 1e-5, largest step
1e-4 s) the explicit solver's steps are bounded by its stability and by the cap
alike. An implicit solver is not bounded by the stiffness; whether that saves time
depends on how many steps it still needs and on what each costs.

Every solver integrates the same N cells of CONFIG's grid (default the flat-foot
walker's map, `configs/flatfoot.toml`; 8 cells, a seeded random sample) from their
initial states for T simulated seconds (default 0.3) with every foot's contacts on
and every actuator off: the gates stay fixed, so the system is one smooth ODE and
every solver solves the same problem (the strategies' switching, identical for
all, is left out). The cells are one vmapped program on one device at the
config's rtol and atol:

- the config's solver with its largest step (`bosh3_cap` for the flat-foot
  walker, `dopri5_cap` for the others: the study's settings, and the baseline of
  the ratios), always run first;
- `dopri5_cap`, `dopri5`, `bosh3_cap`, `bosh3`, `tsit5_cap`, `tsit5`: the explicit
  solvers with and without the cap;
- `kvaerno3`, `kvaerno5` (and `..._cap` with it): ESDIRK, the whole vector field
  implicit (the Newton iteration diffrax's default, its tolerances the
  controller's);
- `kencarp3`, `kencarp4` (and `..._cap`): IMEX, the contact forces' part of the
  accelerations implicit (the vector field with the contacts on minus the same
  with them off) and the rest explicit.

The reference: Dormand-Prince 8(7) at rtol = atol = 1e-10 with the cap. Printed
for each solver: its accepted and rejected steps (summed over the cells), its
compilation, its run (median of `--repeats`), the run's ratio to the baseline's,
and the largest difference of the final states from the reference (max over the
cells and the coordinates, in the state's units: rad, m, rad/s, m/s). Every solver
runs in diffrax's own loop (not jaxwalk's rollouts with their stages unrolled),
so the ratios compare the methods, not the loops.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))

SOLVERS = ("dopri5_cap", "dopri5", "bosh3", "kvaerno3", "kvaerno3_cap", "kvaerno5",
           "kencarp3", "kencarp4", "kencarp4_cap")
ALL = SOLVERS + ("bosh3_cap", "tsit5_cap", "tsit5", "kvaerno5_cap", "kencarp3_cap")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=os.path.join(HERE, "..", "configs",
                                                              "flatfoot.toml"))
    ap.add_argument("--cells", type=int, default=8, help="cells of the sample")
    ap.add_argument("--t-sim", type=float, default=0.3, help="simulated seconds")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per solver")
    ap.add_argument("--solvers", default=",".join(SOLVERS), metavar="A,B",
                    help=f"solvers to compare, from {', '.join(ALL)} (the "
                         "config's solver with the cap, the baseline, is always "
                         "run first)")
    ap.add_argument("--max-steps", type=int, default=200_000,
                    help="step budget of each cell (a cell that runs out is reported)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    names = [s for s in args.solvers.split(",") if s]
    bad = [s for s in names if s not in ALL]
    if bad:
        ap.error(f"--solvers: {', '.join(bad)} not among {', '.join(ALL)}")
    if args.cells < 1 or args.t_sim <= 0 or args.repeats < 1 or args.max_steps < 1:
        ap.error("--cells, --repeats and --max-steps must be >= 1, --t-sim > 0")

    import jaxwalk as jw

    try:
        cfg = jw.load_config(args.config, args.set)
    except jw.ConfigError as e:
        print(f"solvers.py: {e}", file=sys.stderr)
        sys.exit(2)
    base = f"{cfg.options.solver}_cap"
    if base not in ALL:
        sys.exit(f"solvers.py: the config's solver {cfg.options.solver!r} is not one "
                 "of dopri5, bosh3, tsit5")
    names = [base] + [s for s in names if s != base]
    tmp = tempfile.mkdtemp(prefix="jaxwalk-bench-")
    try:
        # a fresh compile cache, so that every compilation is timed as a new one
        jw.configure(cpu_devices=1, cache_dir=os.path.join(tmp, "jit"))
        run(args, cfg, names)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _solver(name):
    import diffrax

    base = name.removesuffix("_cap")
    return {"dopri5": diffrax.Dopri5, "bosh3": diffrax.Bosh3, "tsit5": diffrax.Tsit5,
            "kvaerno3": diffrax.Kvaerno3,
            "kvaerno5": diffrax.Kvaerno5, "kencarp3": diffrax.KenCarp3,
            "kencarp4": diffrax.KenCarp4, "dopri8": diffrax.Dopri8}[base]()


def run(args, cfg, names):
    import diffrax
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxwalk as jw
    from jaxwalk._studies._cellgrid import grid_states
    from jaxwalk._studies._cellmap import parse_grid

    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    o = cfg.options
    model = cfg.model()
    _, ys = grid_states(cfg, parse_grid(cfg))
    ok = np.all(np.isfinite(ys), axis=1)
    pick = np.random.default_rng(args.seed).choice(
        np.flatnonzero(ok), size=min(args.cells, int(ok.sum())), replace=False)
    y0 = jnp.asarray(ys[np.sort(pick)])
    on = jw.Gates.all_on(model.structure)
    off = jw.Gates(contact=jnp.zeros_like(on.contact), actuator=on.actuator)

    def full(t, y, args):
        return jw.vector_field(model, y, on)

    def free(t, y, args):
        return jw.vector_field(model, y, off)

    def contact(t, y, args):
        return jw.vector_field(model, y, on) - jw.vector_field(model, y, off)

    def program(name, rtol, atol, cap):
        solver = _solver(name)
        imex = name.startswith("kencarp")
        terms = (diffrax.MultiTerm(diffrax.ODETerm(free), diffrax.ODETerm(contact))
                 if imex else diffrax.ODETerm(full))
        ctrl = diffrax.PIDController(rtol=rtol, atol=atol, dtmax=cap)

        def one(y):
            sol = diffrax.diffeqsolve(
                terms, solver, 0.0, args.t_sim, None, y, stepsize_controller=ctrl,
                max_steps=args.max_steps, throw=False,
                saveat=diffrax.SaveAt(t1=True))
            return (sol.ys[-1], sol.stats["num_accepted_steps"],
                    sol.stats["num_rejected_steps"],
                    sol.result == diffrax.RESULTS.successful)

        return jax.jit(jax.vmap(one))

    n = y0.shape[0]
    log(f"{cfg.walker.name}: {n} cells, {args.t_sim} s simulated, every contact on; "
        f"rtol {o.rtol}, atol {o.atol}, largest step {o.dt_max} s")
    log("the reference (dopri8, rtol = atol = 1e-10, capped): compiling, running ...")
    t0 = time.perf_counter()
    ref = program("dopri8", 1e-10, 1e-10, float(o.dt_max))(y0)
    y_ref = np.asarray(ref[0])
    log(f"reference (dopri8, rtol = atol = 1e-10, capped): "
        f"{time.perf_counter() - t0:.1f} s")
    if not np.all(np.asarray(ref[3])):
        sys.exit("solvers.py: the reference did not reach --t-sim on every cell; "
                 "raise --max-steps")

    rows = []
    for name in names:
        cap = float(o.dt_max) if name.endswith("_cap") else None
        fn = program(name, float(o.rtol), float(o.atol), cap)
        log(f"{name} ({len(rows) + 1}/{len(names)}): compiling (the implicit solvers "
            "take up to a minute or two) ...")
        t0 = time.perf_counter()
        compiled = fn.lower(y0).compile()
        compile_s = time.perf_counter() - t0
        runs = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            out = jax.block_until_ready(compiled(y0))
            runs.append(time.perf_counter() - t0)
        y1, acc, rej, code = (np.asarray(a) for a in out)
        reached = int(np.sum(code))
        err = np.abs(y1 - y_ref)
        row = dict(solver=name, cap=cap, accepted=int(acc.sum()),
                   rejected=int(rej.sum()),
                   compile_s=compile_s, run_s=statistics.median(runs),
                   cells_reached=reached,
                   max_error=float(np.nanmax(err)) if reached == n else float("nan"))
        rows.append(row)
        log(f"{name}: {row['accepted']} accepted, {row['rejected']} rejected steps; "
            f"compiled {compile_s:.1f} s, run {row['run_s'] * 1e3:.1f} ms; "
            f"{reached}/{n} cells reached {args.t_sim} s")
    base = rows[0]["run_s"]
    for r in rows:
        r["ratio"] = r["run_s"] / base

    if args.json:
        print(json.dumps(dict(walker=cfg.walker.name, cells=n, t_sim=args.t_sim,
                              rtol=o.rtol, atol=o.atol, dt_max=o.dt_max, rows=rows),
                         indent=2))
        return
    print(f"{cfg.walker.name}, {n} cells, {args.t_sim} s simulated, every contact on, "
          f"rtol {o.rtol}, atol {o.atol} (reference: dopri8 at 1e-10, capped; "
          f"ratios to {rows[0]['solver']})")
    print(f"{'solver':<14}{'accepted':>10}{'rejected':>10}{'compile s':>11}"
          f"{'run ms':>10}{'ratio':>8}{'max error':>12}")
    for r in rows:
        err = (f"{r['max_error']:.1e}" if r["cells_reached"] == n
               else f"{r['cells_reached']}/{n} ran")
        print(f"{r['solver']:<14}{r['accepted']:>10}{r['rejected']:>10}"
              f"{r['compile_s']:>11.1f}{r['run_s'] * 1e3:>10.1f}{r['ratio']:>7.2f}x"
              f"{err:>12}")


if __name__ == "__main__":
    main()
