"""The step map's derivatives: Newton from the config's gait, the Jacobian by
forward-mode autodiff against central finite differences, and the Floquet
multipliers at two integration tolerances.

    python benchmarks/stepmap.py [CONFIG ...] [--eps 1e-4,1e-5] [--tols 1e-8,1e-10]
                                 [--fd-tol 1e-12] [--iterations 6] [--json]

CONFIGs default to the three bundled gaits (compass, flatfoot, kneed_walking).
For each: the config walks into its gait; Newton's method on the step map (the
config's `[refine]` settings) from its last footfall, each residual printed with
the time of its pass; at the fixed point, dP/du by `jax.jacfwd` against central
differences of the map integrated at `--fd-tol` (default 1e-12, below the map's
own noise), Richardson-extrapolated: D(h) = (P(u + h e_i) - P(u - h e_i)) / (2 h),
(4 D(h/2) - D(h)) / 3, for each `--eps` h. Printed per h: the largest entry of
|J - D| over the largest entry of |D| (the whole matrix), and the largest
column error over its column's norm among the columns of norm at least 1e-2 of
the largest (a column near zero has no digits to compare). Then the fixed point
refined again with the map integrated at each of `--tols`, and the moduli of
its multipliers (those above 1e-6), their largest relative difference between
the tolerances.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def study(name, eps_list, tols, iterations, fd_tol):
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxwalk as jw
    from jaxwalk.internal import config_step_options, walk_to_gait

    cfg = jw.load_config(name)
    t0 = time.perf_counter()
    gait = walk_to_gait(cfg, "the benchmark")
    walk_s = time.perf_counter() - t0
    opts = config_step_options(cfg, gait.step_period)
    passes = []
    last = [time.perf_counter()]

    def progress(msg):
        now = time.perf_counter()
        if "pass" in msg:
            passes.append(round(now - last[0], 2))
        last[0] = now

    r = jw.refine(gait.model, opts, gait.left_footfall[None, 1:], iterations=iterations,
                  tol=1e-13, progress=progress)
    u = np.asarray(r["u"][0])
    jac = np.asarray(r["jacobian"][0])
    p = jax.jit(jax.vmap(jw.section_map(
        gait.model, dataclasses.replace(opts, rtol=fd_tol, atol=fd_tol))))
    n = u.size

    def central(h):
        us = np.concatenate([u + h * np.eye(n), u - h * np.eye(n)])
        v = np.asarray(p(jnp.asarray(us)))
        return ((v[:n] - v[n:]) / (2 * h)).T

    fd_err = {}
    for eps in eps_list:
        fd = (4 * central(eps / 2) - central(eps)) / 3
        norms = np.linalg.norm(fd, axis=0)
        big = norms >= 1e-2 * norms.max()
        col = np.linalg.norm(jac - fd, axis=0)[big] / norms[big]
        fd_err[f"{eps:g}"] = {"whole": float(np.abs(jac - fd).max() / np.abs(fd).max()),
                              "columns": float(col.max())}
    moduli = {}
    for tol in tols:
        o = dataclasses.replace(opts, rtol=tol, atol=tol)
        rt = jw.refine(gait.model, o, u[None], iterations=iterations, tol=1e-13,
                       progress=lambda m: None)
        m = np.abs(np.asarray(rt["multipliers"][0]))
        moduli[f"{tol:g}"] = [float(x) for x in m[m >= 1e-6]]
    keys = list(moduli)
    k = min(len(moduli[x]) for x in keys)
    a, b = np.asarray(moduli[keys[0]][:k]), np.asarray(moduli[keys[-1]][:k])
    return {
        "config": name, "walk_s": walk_s, "residual": [float(x) for x in r["residual"][0]],
        "pass_s": passes, "jacobian_vs_fd": fd_err, "moduli": moduli,
        "moduli_rel_diff": float(np.max(np.abs(a - b) / b)) if k else None,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("configs", nargs="*", default=["compass", "flatfoot", "kneed_walking"])
    ap.add_argument("--eps", default="1e-4,3e-5,1e-5")
    ap.add_argument("--tols", default="1e-8,1e-10")
    ap.add_argument("--fd-tol", type=float, default=1e-12)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    eps = [float(x) for x in args.eps.split(",")]
    tols = [float(x) for x in args.tols.split(",")]
    import jaxwalk as jw

    jw.configure()
    out = []
    for name in args.configs:
        print(f"[stepmap] {name} ...", file=sys.stderr, flush=True)
        r = study(name, eps, tols, args.iterations, args.fd_tol)
        out.append(r)
        if not args.json:
            print(f"{name}: Newton |P(u) - u| " + ", ".join(f"{x:.1e}" for x in r["residual"])
                  + "   passes (s) " + ", ".join(f"{x:.1f}" for x in r["pass_s"]))
            print("  Jacobian vs Richardson central differences (whole matrix; worst "
                  "column of norm >= 1e-2 of the largest): " +
                  ", ".join(f"h {k}: {v['whole']:.1e}; {v['columns']:.1e}"
                            for k, v in r["jacobian_vs_fd"].items()))
            for k, m in r["moduli"].items():
                print(f"  moduli at {k}: " + ", ".join(f"{x:.6f}" for x in m))
            print(f"  largest relative difference of the moduli: {r['moduli_rel_diff']:.1e}")
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
