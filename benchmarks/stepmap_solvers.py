"""Which solver for Newton's step map? Integration steps, time and accuracy of
each of jaxwalk's solvers on the step map of each bundled gait, at 1e-8 to 1e-12.

    python benchmarks/stepmap_solvers.py [CONFIG ...] [--tols 1e-8,1e-9,1e-10,1e-11,1e-12]
                                         [--solvers dopri5,tsit5,bosh3] [--ref-tol 1e-13]
                                         [--repeats 3] [--json]

CONFIGs default to the three bundled gaits (compass, flatfoot, kneed_walking).
For each: the config walks into its gait (its own rollout options), and the
step map P(u) (one step from the gait's last footfall, mirrored to a left one:
the map `jaxwalk refine` solves, with the config's step cap and switches
located in time) is integrated by each solver at rtol = atol = each tolerance.
Printed per solver and tolerance: accepted and rejected integration steps, the
run's time (median of `--repeats`, compilation apart: one program per solver,
the tolerance traced), and the largest difference of P(u) from the reference
(Dopri5 at `--ref-tol`, default 1e-13), in the state's units (m, rad, m/s,
rad/s). The config's `[refine]` solver and tolerance are marked.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULTS = ("compass", "flatfoot", "kneed_walking")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=list(DEFAULTS))
    ap.add_argument("--tols", default="1e-8,1e-9,1e-10,1e-11,1e-12")
    ap.add_argument("--solvers", default="dopri5,tsit5,bosh3")
    ap.add_argument("--ref-tol", type=float, default=1e-13)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    tols = [float(t) for t in a.tols.split(",")]
    solvers = [s.strip() for s in a.solvers.split(",") if s.strip()]
    if a.repeats < 1 or not tols or not solvers:
        sys.exit("--repeats >= 1, and at least one tolerance and one solver")

    import jaxwalk as jw

    jw.configure()
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxwalk.internal import (
        config_step_options,
        left_footfall,
        section_step,
        walk_to_gait,
    )

    @eqx.filter_jit
    def step(model, u, opts):
        pu, r = section_step(model, opts)(u)  # the step map refine solves
        return pu, r.n_accepted, r.n_rejected

    rows = []
    for name in a.configs:
        cfg = jw.load_config(name)
        gait = walk_to_gait(cfg, "benchmark its step map")
        n = int(gait.walk.n_steps)
        base = config_step_options(cfg, float(np.asarray(gait.walk.step_period)[n]))
        u = jnp.asarray(left_footfall(gait.model, gait.walk))[1:]  # no hip x

        def run(solver, tol, timed):
            o = dataclasses.replace(base, solver=solver, rtol=tol, atol=tol).traced()
            out = jax.device_get(step(gait.model, u, o))  # compiles once per solver
            times = []
            for _ in range(a.repeats if timed else 0):
                t0 = time.perf_counter()
                out = jax.device_get(step(gait.model, u, o))
                times.append(time.perf_counter() - t0)
            return out, (statistics.median(times) if times else None)

        (ref, _, _), _ = run("dopri5", a.ref_tol, False)
        print(f"{name}: reference Dopri5 at {a.ref_tol:g}; [refine] {base.solver} at "
              f"{base.rtol:g}", file=sys.stderr, flush=True)
        for solver in solvers:
            for tol in tols:
                (p, acc, rej), secs = run(solver, tol, True)
                err = float(np.max(np.abs(np.asarray(p) - np.asarray(ref))))
                rows.append({"config": name, "solver": solver, "tol": tol,
                             "accepted": int(acc), "rejected": int(rej), "run_s": secs,
                             "error": err,
                             "refine": solver == base.solver and tol == base.rtol})
                r = rows[-1]
                print(f"  {solver:7s} {tol:7.0e}: {r['accepted']:7d} accepted, "
                      f"{r['rejected']:5d} rejected, {secs * 1e3:8.1f} ms, "
                      f"|P - P_ref| {err:.1e}" + ("  <- [refine]" if r["refine"] else ""),
                      file=sys.stderr, flush=True)
    if a.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'config':14s} {'solver':7s} {'tol':>7s} {'accepted':>9s} {'rejected':>9s} "
          f"{'run (ms)':>9s} {'|P - ref|':>10s}")
    for r in rows:
        print(f"{r['config']:14s} {r['solver']:7s} {r['tol']:7.0e} {r['accepted']:9d} "
              f"{r['rejected']:9d} {r['run_s'] * 1e3:9.1f} {r['error']:10.1e}"
              + ("  [refine]" if r["refine"] else ""))


if __name__ == "__main__":
    main()
