"""The step map's derivatives: Newton from the config's gait, the Jacobian by
forward-mode autodiff against central finite differences, and the Floquet
multipliers at two integration tolerances.

    python benchmarks/stepmap.py [CONFIG ...] [--eps 1e-4,1e-5] [--tols 1e-8,1e-10]
                                 [--fd-tol 1e-12] [--orders 1.5,2] [--iterations 6]
                                 [--json]

CONFIGs default to the three bundled gaits (compass, flatfoot, kneed_walking).
For each: the config walks into its gait; Newton's method on the step map (the
config's `[refine]` settings) from its last footfall, each residual printed with
the time of its pass; at the fixed point, dP/du by `jax.jacfwd` against central
differences of the map integrated at `--fd-tol` (default 1e-12, below the map's
own noise), D(h) = (P(u + h e_i) - P(u - h e_i)) / (2 h), Richardson-extrapolated
over h, h/2, h/4, ... to remove the error terms h^p of `--orders` one after the
other, each by (2^p E(h/2) - E(h)) / (2^p - 1), for each `--eps` h. The default
removes h^1.5 and then h^2: a central difference of a smooth map errs by h^2,
but the contact force grows as depth^1.5 from touchdown, so the map's second
derivative is not bounded there and D(h) converges as h^1.5 (measured on the
compass and flat-foot maps); `--orders 2` is the classical (4 D(h/2) - D(h)) / 3.
Printed per h: the largest entry of
|J - D| over the largest entry of |D| (the whole matrix), and the largest
column error over its column's norm among the columns of norm at least 1e-2 of
the largest (a column near zero has no digits to compare), for Newton's
Jacobian (the map at `[refine]`'s tolerance: autodiff differentiates the steps
the solver took, whose error control watches the state, not its derivatives)
and for the Jacobian of the map at `--fd-tol` (autodiff against differences of
one and the same map). Then the fixed point refined again with the map
integrated at each of `--tols`, and the moduli of its multipliers (those above
1e-6), the largest relative difference of the dominant ones (above a tenth of
the largest) between the tolerances.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def study(name, eps_list, tols, iterations, fd_tol, orders=(1.5, 2.0)):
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
    fine = jw.section_map(gait.model, dataclasses.replace(opts, rtol=fd_tol, atol=fd_tol))
    p = jax.jit(jax.vmap(fine))
    jac_fine = np.asarray(jax.jit(jax.jacfwd(fine))(jnp.asarray(u)))
    n = u.size

    def central(h):
        us = np.concatenate([u + h * np.eye(n), u - h * np.eye(n)])
        v = np.asarray(p(jnp.asarray(us)))
        return ((v[:n] - v[n:]) / (2 * h)).T

    def extrapolated(h):
        est = [central(h / 2**k) for k in range(len(orders) + 1)]
        for p_ in orders:  # each pass removes one error term, one estimate fewer
            est = [(2**p_ * fine - coarse) / (2**p_ - 1)
                   for coarse, fine in zip(est[:-1], est[1:])]
        return est[0]

    def errors(j, fd):
        norms = np.linalg.norm(fd, axis=0)
        big = norms >= 1e-2 * norms.max()
        col = np.linalg.norm(j - fd, axis=0)[big] / norms[big]
        return {"whole": float(np.abs(j - fd).max() / np.abs(fd).max()),
                "columns": float(col.max())}

    fd_err, fd_err_fine = {}, {}
    for eps in eps_list:
        fd = extrapolated(eps)
        fd_err[f"{eps:g}"] = errors(jac, fd)  # Newton's Jacobian, at [refine]'s tolerance
        fd_err_fine[f"{eps:g}"] = errors(jac_fine, fd)  # autodiff of the same map
    moduli = {}
    for tol in tols:
        o = dataclasses.replace(opts, rtol=tol, atol=tol)
        rt = jw.refine(gait.model, o, u[None], iterations=iterations, tol=1e-13,
                       progress=lambda m: None)
        m = np.abs(np.asarray(rt["multipliers"][0]))
        moduli[f"{tol:g}"] = [float(x) for x in m[m >= 1e-6]]
    keys = list(moduli)
    # the dominant moduli: those above a tenth of the largest (the small ones have
    # few digits at these tolerances: 3e-5 and 4e-5 on the flat-foot map)
    k = min(sum(x >= 0.1 * max(moduli[t]) for x in moduli[t]) for t in keys)
    a, b = np.asarray(moduli[keys[0]][:k]), np.asarray(moduli[keys[-1]][:k])
    return {
        "config": name, "orders": list(orders), "walk_s": walk_s, "residual": [float(x) for x in r["residual"][0]],
        "pass_s": passes, "jacobian_vs_fd": fd_err, "fd_tol_jacobian_vs_fd": fd_err_fine,
        "moduli": moduli,
        "moduli_rel_diff": float(np.max(np.abs(a - b) / b)) if k else None,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("configs", nargs="*", default=["compass", "flatfoot", "kneed_walking"])
    ap.add_argument("--eps", default="1e-4,3e-5,1e-5")
    ap.add_argument("--tols", default="1e-8,1e-10")
    ap.add_argument("--fd-tol", type=float, default=1e-12)
    ap.add_argument("--orders", default="1.5,2",
                    help="error exponents removed by Richardson extrapolation, in turn")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    eps = [float(x) for x in args.eps.split(",")]
    tols = [float(x) for x in args.tols.split(",")]
    orders = [float(x) for x in args.orders.split(",")]
    import jaxwalk as jw

    jw.configure()
    out = []
    for name in args.configs:
        print(f"[stepmap] {name} ...", file=sys.stderr, flush=True)
        r = study(name, eps, tols, args.iterations, args.fd_tol, orders)
        out.append(r)
        if not args.json:
            print(f"{name}: Newton |P(u) - u| " + ", ".join(f"{x:.1e}" for x in r["residual"])
                  + "   passes (s) " + ", ".join(f"{x:.1f}" for x in r["pass_s"]))
            print("  against Richardson central differences at --fd-tol (orders "
                  + ", ".join(f"{o:g}" for o in r["orders"]) + "; whole matrix; worst "
                  "column of norm >= 1e-2 of the largest):")
            for what, key in (("Newton's Jacobian ([refine] tolerance)", "jacobian_vs_fd"),
                              ("the Jacobian at --fd-tol", "fd_tol_jacobian_vs_fd")):
                print(f"    {what}: " + ", ".join(
                    f"h {k}: {v['whole']:.1e}; {v['columns']:.1e}"
                    for k, v in r[key].items()))
            for k, m in r["moduli"].items():
                print(f"  moduli at {k}: " + ", ".join(f"{x:.6f}" for x in m))
            print("  largest relative difference of the dominant moduli (above a tenth of the "
                  f"largest): {r['moduli_rel_diff']:.1e}")
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
