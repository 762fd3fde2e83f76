"""jaxwalk's one Newton against optimistix's root finder, where jaxwalk could use
either.

    python benchmarks/newton.py [--json]

1. **The grids' reduced initial states** (`configs/flatfoot.toml`'s 2560 cells,
   `configs/compass.toml`'s 384): the grid's program (each cell's start solved
   inside one vmapped program, as `jaxwalk cellmap` does) traced, compiled and
   run with the walkers' `solve_root` (jaxwalk's Newton in a
   `jax.lax.while_loop`) and with `optimistix.root_find(optimistix.Newton)` in
   its place (the same tolerances, 1e-13 relative and absolute, 40 steps):
   seconds to trace and lower, to compile, to run (best of 3), and the largest
   difference between the two grids' states.
2. **The compass gait's step map** (Newton on P(u) - u from the gait's two last
   footfalls, the `[refine]` defaults: Dopri5 at 1e-10, |P(u) - u| < 1e-10, at
   most 8 updates): `jaxwalk.refine` (a compiled pass called from the host, a
   pass at a time) against one program of `optimistix.root_find` over both
   candidates (vmapped), each from a cold start (no compile cache): seconds
   with its compilation, seconds for a second run, and the residual reached.

The persistent compile cache is off for the whole run, so every figure includes
the compilation it names.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402

import jaxwalk as jw  # noqa: E402
from jaxwalk.internal import (  # noqa: E402
    config_step_options,
    grid_points,
    parse_grid,
    start_program,
    walk_to_gait,
)
from jaxwalk.walkers import _compass, _flatfoot  # noqa: E402


def optx_solve_root(f, y0, *, tol: float = 1e-13, max_steps: int = 40):
    """`solve_root` written with optimistix: Newton, Cauchy termination."""
    y0 = jnp.asarray(y0, dtype=float)
    sol = optx.root_find(f, optx.Newton(rtol=tol, atol=tol), y0, max_steps=max_steps,
                         throw=False)
    return sol.value


def grid_program(cfg):
    """The grid's start program (as `jaxwalk cellmap` builds it) and its points."""
    axes = parse_grid(cfg)
    n = int(np.prod([len(a.values) for a in axes]))
    return start_program(cfg, axes), jnp.asarray(grid_points(axes, np.arange(n)))


def time_grid(cfg, root):
    """(trace + lower s, compile s, run s, states) with `root` as the walkers'
    solve_root."""
    saved = _flatfoot.solve_root, _compass.solve_root
    _flatfoot.solve_root = _compass.solve_root = root
    try:
        fun, pts = grid_program(cfg)
        t0 = time.perf_counter()
        lowered = fun.trace(pts).lower()
        t1 = time.perf_counter()
        compiled = lowered.compile()
        t2 = time.perf_counter()
        runs = []
        for _ in range(3):
            t = time.perf_counter()
            ys = np.asarray(jax.block_until_ready(compiled(pts)))
            runs.append(time.perf_counter() - t)
        return t1 - t0, t2 - t1, min(runs), ys
    finally:
        _flatfoot.solve_root, _compass.solve_root = saved


def time_refine(cfg):
    """jaxwalk.refine and an optimistix program on the compass step map:
    {name: (cold s, warm s, largest final residual)}."""
    gait = walk_to_gait(cfg, "benchmark")
    model, opts = gait.model, config_step_options(cfg, gait.step_period)
    u0 = np.repeat(gait.left_footfall[None, 1:], 2, 0)
    out = {}
    for k in range(2):
        t = time.perf_counter()
        r = jw.refine(model, opts, u0, iterations=8, tol=1e-10, progress=lambda m: None)
        out.setdefault("jaxwalk", []).append(time.perf_counter() - t)
    out["jaxwalk"].append(float(np.max(r["final"])))
    p = jw.section_map(model, opts.traced())

    @jax.jit
    def solve(u0):
        def one(u):
            sol = optx.root_find(lambda v, _: p(v) - v, optx.Newton(rtol=1e-10, atol=1e-10),
                                 u, max_steps=8, throw=False)
            return sol.value, jnp.linalg.norm(p(sol.value) - sol.value)
        return jax.vmap(one)(u0)

    for k in range(2):
        t = time.perf_counter()
        _, res = jax.block_until_ready(solve(jnp.asarray(u0)))
        out.setdefault("optimistix", []).append(time.perf_counter() - t)
    out["optimistix"].append(float(np.max(np.asarray(res))))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="the figures as JSON on stdout")
    args = ap.parse_args(argv)
    report = {"grids": {}, "refine": {}}
    for name in ("flatfoot", "compass"):
        cfg = jw.load_config(f"configs/{name}.toml")
        mine = time_grid(cfg, jw.solve_root)
        theirs = time_grid(cfg, optx_solve_root)
        both = np.isfinite(mine[3]) & np.isfinite(theirs[3])
        diff = float(np.max(np.abs(mine[3][both] - theirs[3][both]), initial=0.0))
        same_nan = bool(np.array_equal(np.isfinite(mine[3]), np.isfinite(theirs[3])))
        report["grids"][name] = {"jaxwalk": mine[:3], "optimistix": theirs[:3],
                                 "max_state_difference": diff, "same_invalid_cells": same_nan}
        print(f"{name} grid ({len(mine[3])} cells): trace+lower / compile / run (s): "
              f"jaxwalk {mine[0]:.2f} / {mine[1]:.2f} / {mine[2]:.3f}, optimistix "
              f"{theirs[0]:.2f} / {theirs[1]:.2f} / {theirs[2]:.3f}; ratio of the "
              f"sums {sum(theirs[:3]) / sum(mine[:3]):.2f}; states differ by at most "
              f"{diff:.1e}, invalid cells the same: {same_nan}", file=sys.stderr)
    r = time_refine(jw.load_config("configs/compass.toml"))
    report["refine"]["compass"] = r
    for k, (cold, warm, res) in r.items():
        print(f"compass step map, {k}: {cold:.1f} s cold (compiling), {warm:.2f} s warm, "
              f"final |P(u) - u| {res:.1e}", file=sys.stderr)
    if args.json:
        print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
