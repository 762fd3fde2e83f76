r"""The step-to-step map, its derivatives, fixed points and Floquet multipliers.

The Poincare section is the start of a double support: a foot has just landed. A
symmetric two-legged walker's period-one gait maps a left footfall to a right
footfall that is its mirror image (left and right bodies swapped), so the map
studied here is

$$P(u) = \mathrm{drop}_x\big(M\, S((0, u))\big),$$

$S$ one step of a rollout from a left footfall (the state `(x, u)` with the hip at
x = 0) to the next footfall, located inside the integration step as the rollout
does; $M$ the mirror (swap every `left_*` body with its `right_*` twin); the hip's
x is dropped because the motion does not depend on it. The section is located
by root finding: Newton's method on the landing foot's depth along the solver's
dense output within the step where it crosses zero (`exact_sections`), so that
the section state lies on the section to round-off and its derivatives are
those of the root. A gait is a fixed point $P(u^*) = u^*$; derivatives come
from `jax.jacfwd` through the rollout (forward mode through its loops). The map
inherits the rollout's discretisation: its step sequence changes with the
state, so S is smooth only to the integration tolerance, and the derivatives
agree with finite differences to about that.

[`refine`][] runs Newton's method on $P(u) - u$ (the Jacobian from autodiff),
batched over any number of candidates at once. The **Floquet multipliers** are
the eigenvalues of $\partial P / \partial u$ at the fixed point: one is about 0
(the direction along the flow, which the section removes), and the gait is
stable when all others lie inside the unit circle.
"""

from __future__ import annotations

import dataclasses
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._io import LOG
from ._rollout import rollout
from ._strategies import DSLF, RolloutOptions


def mirror_permutation(structure) -> np.ndarray:
    """Index permutation of the state (q, qd) that swaps every `left_*` body with
    its `right_*` twin (a ValueError if a body has no twin)."""
    names = structure.body_names
    perm = list(range(structure.n_q))
    for b, name in enumerate(names):
        for a, c in (("left", "right"), ("right", "left")):
            if name.startswith(a):
                twin = c + name[len(a):]
                if twin not in names:
                    raise ValueError(f"{structure.name}: body {name!r} has no mirror "
                                     f"twin {twin!r}")
                perm[2 + b] = 2 + names.index(twin)
    n = structure.n_q
    return np.array(perm + [n + i for i in perm])


def step_options(opts: RolloutOptions, period: float) -> RolloutOptions:
    """Rollout options for one step of a gait of about `period` seconds."""
    return dataclasses.replace(opts, max_steps=1, stop_when_periodic=False,
                               t_max=4.0 * period, n_save=0, exact_sections=True)


def section_map(model, opts: RolloutOptions):
    """P(u) of the module doc, for `opts` from [`step_options`][]."""
    perm = jnp.asarray(mirror_permutation(model.structure))

    def p(u):
        y0 = jnp.concatenate([jnp.zeros(1, dtype=u.dtype), u])
        res = rollout(model, y0, opts, DSLF)
        y1 = res.section_y[1][perm]
        return y1[1:]

    return p


@eqx.filter_jit
def _newton_pass(model, u, opts: RolloutOptions):
    """One Newton pass on every candidate `u (k, n)`: (u + du, |P(u) - u|, dP/du at
    u), P(u) and dP/du from one forward-mode pass (the primal rides along)."""
    p = section_map(model, opts)

    def p_twice(u):
        pu = p(u)
        return pu, pu

    def newton(u):
        jac, pu = jax.jacfwd(p_twice, has_aux=True)(u)
        f = pu - u
        du = jnp.linalg.solve(jac - jnp.eye(u.shape[0]), -f)
        return u + du, jnp.linalg.norm(f), jac

    return jax.vmap(newton)(u)


ROUND_OFF = 1e-12  # |P(u) - u| below this: the fixed point is exact to round-off
STALL = 1e-9  # below this, a residual that no longer halves sits on the map's floor


def _settled(norm, prev):
    """Candidates whose Newton iteration has nothing more to gain: residual at
    round-off, stalled on the map's noise floor, or not finite."""
    stalled = (norm < STALL) & (norm > 0.5 * prev)
    return ~np.isfinite(norm) | (norm < ROUND_OFF) | stalled


def refine(model, opts: RolloutOptions, u0, *, iterations: int = 8, progress=None):
    """Newton's method on P(u) - u from the candidates `u0 (k, 2 n_q - 1)` (left
    footfalls without the hip's x), all at once, for at most `iterations`
    updates: it stops as soon as every candidate's residual is at round-off
    (below 1e-12) or has stalled below 1e-9 (the map's own noise). One compiled
    program serves any number of iterations; `progress(message)` hears of each
    pass (default: the logger `"jaxwalk"` at INFO).

    Returns a dict of numpy arrays: `u (k, n)` the last iterate, `residual (k,
    passes)` the norm of P(u) - u before each update and at the last iterate,
    `jacobian (k, n, n)` dP/du at the last iterate, `multipliers (k, n)` its
    eigenvalues (largest modulus first), `stable (k,)` all but the flow multiplier
    inside the unit circle."""
    progress = progress or LOG.info  # from Python: the logger "jaxwalk", at INFO
    u = jnp.asarray(u0, dtype=float)
    topts = opts.traced()
    norms, prev = [], np.full(u.shape[0], np.inf)
    if progress is not None:
        progress(f"Newton on {u.shape[0]} candidate(s), at most {iterations} updates "
                 "(the first pass compiles the step map and its derivatives) ...")
    t0 = time.perf_counter()
    for k in range(iterations + 1):
        nxt, norm, jac = jax.device_get(_newton_pass(model, u, topts))
        norms.append(norm)
        if progress is not None:
            finite = norm[np.isfinite(norm)]
            worst = f"{finite.max():.1e}" if finite.size else "nan"
            progress(f"Newton pass {k}: largest |P(u) - u| {worst} over {len(norm)} "
                     f"candidate(s) ({time.perf_counter() - t0:.1f} s)")
        if k == iterations or np.all(_settled(norm, prev)):
            break
        u, prev = jnp.asarray(nxt), norm
    u = np.asarray(u)
    res = np.stack(norms, axis=1)
    mult = np.linalg.eigvals(jac)
    order = np.argsort(-np.abs(mult), axis=1)
    mult = np.take_along_axis(mult, order, 1)
    # the flow multiplier is the smallest: stability asks the others inside
    stable = np.all(np.abs(mult[:, :-1]) < 1.0, axis=1)
    return {"u": u, "residual": res, "jacobian": jac, "multipliers": mult,
            "stable": stable}


def walk_to_gait(cfg, needed_for: str):
    """(model, rollout) of the config's initial state walked into its gait; a
    ConfigError saying what it was `needed_for` when it reaches none."""
    from ._config import ConfigError
    from ._rollout import simulate
    from ._strategies import OUTCOME_NAMES, PERIODIC

    model = cfg.model()
    walk = jax.device_get(simulate(model, cfg.initial_state(), cfg.options))
    if int(walk.outcome) != PERIODIC:
        raise ConfigError(f"{cfg.path}: the initial state reaches no periodic gait "
                          f"({OUTCOME_NAMES[int(walk.outcome)]} after "
                          f"{int(walk.n_steps)} steps); {needed_for}")
    return model, walk


def config_fixed_point(cfg, *, iterations: int = 6, progress=None) -> dict:
    """Walk the config's initial state into its gait, refine the gait's fixed point
    from its last two footfalls (one mirrored) by Newton's method and report it (a
    dict, JSON-ready): `residual` per iteration, `speed`, `step_length`,
    `step_period` of one step from the fixed point, `section_state` (a left
    footfall, hip at x = 0), `multipliers` as [re, im] pairs, `moduli`, `stable`,
    `footfalls_agree` (both footfalls refined to the same point, to 1e-9), and the
    rollout's own periodicity residual for comparison (`periodicity_std`, the
    speeds' standard deviation over its last N_c steps)."""
    from ._rollout import simulate

    model, walk = walk_to_gait(cfg, "refine a state that reaches a gait")
    n = int(walk.n_steps)
    perm = mirror_permutation(model.structure)
    secs = np.asarray(walk.section_y[n - 1: n + 1])
    leads = np.asarray(walk.section_lead[n - 1: n + 1])
    left = np.where(leads[:, None] == 1, secs[:, perm], secs)
    opts = step_options(cfg.options, float(walk.gait_period))
    r = refine(model, opts, left[:, 1:], iterations=iterations, progress=progress)
    y_star = np.concatenate([[0.0], r["u"][0]])
    one = jax.device_get(simulate(model, jnp.asarray(y_star), opts, DSLF))
    mult = r["multipliers"][0]
    k = cfg.options.n_check
    speeds = np.asarray(walk.step_speed[max(1, n - k + 1): n + 1])
    return {
        "walker": cfg.walker.name,
        "residual": [float(v) for v in r["residual"][0]],
        "speed": float(one.step_speed[1]),
        "step_length": float(one.step_length[1]),
        "step_period": float(one.step_period[1]),
        "section_state": [float(v) for v in y_star],
        "multipliers": [[float(z.real), float(z.imag)] for z in mult],
        "moduli": [float(abs(z)) for z in mult],
        "stable": bool(r["stable"][0]),
        "footfalls_agree": bool(np.abs(r["u"][0] - r["u"][1]).max() < 1e-9),
        "periodicity_std": float(np.std(speeds)),
    }


def cellmap_fixed_points(cfg, arrays: dict, *, iterations: int = 6,
                         tol: float = 1e-6, progress=None) -> dict:
    """Refine every periodic cell of a cell map at once (`arrays` as
    `jaxwalk._cellmap.load_result` gives them) and merge the fixed points that
    agree to `tol` (max-norm, relative to 1 + |u|). Returns a dict: `candidates`,
    `converged` (final residual below 1e-9), and `gaits`: one dict per distinct
    fixed point (`cells`, `residual`, `section_state`, `multipliers`, `moduli`,
    `stable`, `speed`, `step_length`, `step_period`), most cells first."""
    from ._config import ConfigError
    from ._rollout import simulate
    from ._strategies import PERIODIC

    model = cfg.model()
    perm = mirror_permutation(model.structure)
    cells = np.flatnonzero(arrays["outcome"] == PERIODIC)
    if cells.size == 0:
        raise ConfigError("the cell map has no periodic cell to refine")
    ys = np.asarray(arrays["section_state"])[cells]
    lead = np.asarray(arrays["n_steps"])[cells] % 2  # sections alternate, 0 = DSLF
    ys = np.where(lead[:, None] == 1, ys[:, perm], ys)
    opts = step_options(cfg.options, float(np.nanmax(arrays["gait_period"][cells])))
    r = refine(model, opts, ys[:, 1:], iterations=iterations, progress=progress)
    final = r["residual"][:, -1]
    ok = np.isfinite(final) & (final < 1e-9)
    groups: list[list[int]] = []
    for i in np.flatnonzero(ok):
        for g in groups:
            ref = r["u"][g[0]]
            if np.all(np.abs(r["u"][i] - ref) <= tol * (1.0 + np.abs(ref))):
                g.append(i)
                break
        else:
            groups.append([i])
    groups.sort(key=len, reverse=True)
    gaits = []
    for g in groups:
        i = g[0]
        y_star = np.concatenate([[0.0], r["u"][i]])
        one = jax.device_get(simulate(model, jnp.asarray(y_star), opts, DSLF))
        mult = r["multipliers"][i]
        gaits.append({
            "cells": len(g), "residual": float(final[i]),
            "section_state": [float(v) for v in y_star],
            "multipliers": [[float(z.real), float(z.imag)] for z in mult],
            "moduli": [float(abs(z)) for z in mult], "stable": bool(r["stable"][i]),
            "speed": float(one.step_speed[1]), "step_length": float(one.step_length[1]),
            "step_period": float(one.step_period[1]),
        })
    return {"walker": cfg.walker.name, "candidates": int(cells.size),
            "converged": int(ok.sum()), "gaits": gaits}
