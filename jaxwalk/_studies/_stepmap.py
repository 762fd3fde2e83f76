r"""Newton's method on the step map (`jaxwalk._studies._section`): its fixed
points, one per gait, and their Floquet multipliers (`jaxwalk._studies._floquet`).

[`refine`][] runs Newton's method on $P(u) - u$ (the Jacobian from autodiff),
batched over any number of candidates at once; [`config_fixed_point`][] from the
gait a config walks into, [`cellmap_fixed_points`][] from one cell of each gait of
a cell map.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._config import ConfigError
from .._io import LOG
from .._physics._newton import Newton, NewtonCode, newton_pass, newton_start
from .._sim._programs import cached_jit
from .._sim._rollout import simulate
from .._sim._strategies import (
    DSLF,
    PERIODIC,
    RolloutOptions,
    cycle_stats,
)
from ._floquet import floquet_multipliers, multiplier_pairs, unstable_count
from ._record import Record
from ._section import (
    PERIOD_UNKNOWN,
    PassKinds,
    config_step_options,
    left_footfalls,
    map_figures,
    map_footfalls,
    map_tolerances,
    mirror_permutation,
    section_step,
    walk_to_gait,
)

STALL = 1e-9  # below this, a residual that no longer halves sits on the map's floor
DEFAULT_TOL = 1e-10  # Newton converged: |P(u) - u| below this (`refine.tol`)


@cached_jit
def _newton_pass(model, state: Newton, opts: RolloutOptions, tol, max_steps, stall):
    """One pass of Newton's method
    ([`newton_pass`][jaxwalk._physics._newton.newton_pass]) on P(u) - u for every
    candidate row of `state`, P and dP/du from one forward-mode pass (the primal
    rides along); the state's aux is (dP/du, the map's (speed, length, period)
    from [`map_figures`][jaxwalk._studies._section.map_figures]) at the iterate
    evaluated. Below `stall` (traced: `STALL`, or 0 where the pass may not judge
    it: [`judges_stall`][jaxwalk._studies._section.judges_stall]) a residual that
    stops halving ends its row."""
    p, k = section_step(model, opts), map_footfalls(opts)

    def p_twice(u):
        pu, res = p(u)
        return pu, (pu, map_figures(res, k))

    def linearize(u):
        jac, (pu, figures) = jax.jacfwd(p_twice, has_aux=True)(u)
        return pu - u, jac - jnp.eye(u.shape[0]), (jac, figures)

    return newton_pass(linearize, state, tol=tol, max_steps=max_steps, stall=stall)


@cached_jit
def _chord_pass(model, state: Newton, opts: RolloutOptions, tol, max_steps, stall):
    """One pass of the chord method on P(u) - u for every candidate row of
    `state`: as [`_newton_pass`][], but P alone is evaluated (no derivatives) and
    the update solves with the dP/du kept in the state's aux by the Newton pass
    before (the aux's figures are the new iterate's): a pass without the
    forward-mode tangents of dP/du."""
    p, k = section_step(model, opts), map_footfalls(opts)

    def linearize(u, aux):
        jac, _ = aux
        pu, res = p(u)
        return pu - u, jac - jnp.eye(u.shape[0]), (jac, map_figures(res, k))

    return newton_pass(linearize, state, tol=tol, max_steps=max_steps, stall=stall,
                       with_aux=True)


def _pass_args(opts: RolloutOptions, u0, tol: float, iterations: int):
    """(the Newton state of the candidates `u0 (k, width)`, padded to the
    program's rows, the traced options, (tol, max_steps)): the arguments of
    [`_newton_pass`][] after the model, built one way for [`refine`][] and its
    [`prefetch_refine`][]. The rows: k rounded up to a power of two, at least 2
    (the last candidate repeated), so that one compiled pass serves a config's
    two footfalls and a map's one gait, and any count up to the next power of
    two."""
    u0 = np.asarray(u0, dtype=float)
    k, width = u0.shape
    lanes = max(2, 1 << (k - 1).bit_length())
    state = newton_start(np.concatenate([u0, np.repeat(u0[-1:], lanes - k, 0)]),
                         aux=(jnp.zeros((lanes, width, width)), jnp.zeros((lanes, 3))))
    return state, opts.traced(), (jnp.asarray(tol, dtype=float), jnp.asarray(iterations))


def _stall(judged: bool):
    """The passes' traced `stall` argument: `STALL` where the pass judges it."""
    return jnp.asarray(STALL if judged else 0.0, dtype=float)


def prefetch_refine(model, opts: RolloutOptions, k: int) -> None:
    """Make the passes (Newton's and the chord method's) of a later [`refine`][]
    of `k` candidates on `model`
    with `opts` (its static fields and shapes; floats such as the step period,
    the tolerance and the count of updates are traced and may differ) ready in
    the background ([`cached_jit`][jaxwalk._sim._programs.cached_jit]'s
    `prefetch`): their programs read or traced, and compiled or loaded, while
    the caller walks to the gait that gives the candidates."""
    width = 2 * model.structure.n_q - 1
    state, topts, targs = _pass_args(opts, np.zeros((k, width)), DEFAULT_TOL, 1)
    _newton_pass.prefetch(model, state, topts, *targs, _stall(True))
    _chord_pass.prefetch(model, state, topts, *targs, _stall(False))


NEWTON_ENDS = {  # how a Newton solve that did not converge ended, in words
    "max_steps": "out of updates",
    "stalled": "stalled on the map's noise: its residual stopped halving",
    "not_finite": "the map left its domain: no footfall from an iterate",
}


def no_fixed_point(cfg, what: str, residual: float, tol: float,
                   iterations: int | None = None, ended: str | None = None) -> str:
    """The one line of a Newton solve on the config's step map that did not
    converge (`what` names where; `ended` how, where known: a
    [`NewtonCode`][jaxwalk._physics._newton.NewtonCode]'s name in lower case),
    with what to try."""
    rtol, atol = map_tolerances(cfg)
    after = f" after {iterations} update(s)" if iterations is not None else ""
    how = f" ({NEWTON_ENDS[ended]})" if ended in NEWTON_ENDS else ""
    return (f"{what}: Newton on the step map did not converge: |P(u) - u| = "
            f"{residual:.1e}{after}{how}, {tol:g} needed (refine.tol); try a tighter "
            f"integration of the map (refine.rtol, refine.atol, now {rtol:g}, "
            f"{atol:g}), more --iterations, or a looser refine.tol")


@dataclasses.dataclass(frozen=True, eq=False)
class NewtonResult(Record):
    """What [`refine`][jaxwalk.refine] found for k candidates (numpy arrays; fields
    also read as keys): `u (k, n)` the fixed point where converged (the last
    iterate with its update), else the last finite iterate, `residual` a list of
    k arrays, each the norm of P(u) - u at every iterate its candidate evaluated,
    `final (k,)` the last of those, `code (k,)` how its Newton ended (a
    [`NewtonCode`][jaxwalk._physics._newton.NewtonCode]: 0 converged, 1 the most
    updates, 2 stalled on the map's noise, 3 not finite: the map left its
    domain), `jacobian (k, n, n)` dP/du at the last iterate a Newton pass
    evaluated (the chord passes after it reuse it: an iterate where |P(u) - u|
    was below [`CHORD_FROM`][jaxwalk._studies._section.chord_next], or the last
    one), `figures (k, 3)` the map's speed
    (m/s), length (m) and period (s) at the last iterate evaluated (one step, or
    the stride's cycle), `multipliers (k, n)` its eigenvalues (largest
    modulus first), `converged (k,)` the final residual below the tolerance,
    `stable (k,)` converged and all but the flow multiplier inside the unit
    circle (False where not converged: no fixed point, no verdict), `tol` the
    tolerance, `passes` the kind of each pass in turn (`"newton"`, or `"chord"`:
    P alone, the Jacobian of the Newton pass before reused)."""

    u: np.ndarray
    residual: list
    final: np.ndarray
    code: np.ndarray
    jacobian: np.ndarray
    figures: np.ndarray
    multipliers: np.ndarray
    stable: np.ndarray
    converged: np.ndarray
    tol: float
    passes: list


@dataclasses.dataclass(frozen=True, eq=False)
class FixedPoint(Record):
    """The fixed point of [`config_fixed_point`][jaxwalk.config_fixed_point]
    (fields also read as keys, as in the JSON of `jaxwalk refine --json`):
    `walker`, `per` (`footfall`: the step map; `cycle`: the stride map, the step
    figures the cycle's), `residual` (|P(u) - u| per iteration), `passes` (the
    kind of the pass that evaluated each residual: `"newton"`, or `"chord"`: the
    Jacobian of the Newton pass before reused; [`refine`][jaxwalk.refine]),
    `speed`,
    `step_length`, `step_period` of one step from the fixed point (from the
    last iterate Newton evaluated, within `tol` of it),
    `section_state` (a left footfall, hip at x = 0), `multipliers` as [re, im]
    pairs, `moduli`, `stable`, `footfalls_agree` (both footfalls refined to the
    same point, to 1e-9: Newton stops when one of them has converged, and the
    other's last iterate is compared with it) and `periodicity_std` (the
    rollout's own periodicity residual for comparison: the speeds' standard
    deviation over its last N_c steps); `converged` (the residual below `tol`, `refine.tol`): where False
    the point is no fixed point, `stable` is None and the figures are those
    of the last iterate; `newton` how Newton ended (`"converged"`,
    `"max_steps"`, `"stalled"`, `"not_finite"`: a
    [`NewtonCode`][jaxwalk._physics._newton.NewtonCode]'s name)."""

    walker: str
    per: str
    converged: bool
    newton: str
    tol: float
    residual: list
    passes: list
    speed: float
    step_length: float
    step_period: float
    section_state: list
    multipliers: list
    moduli: list
    stable: bool | None
    footfalls_agree: bool
    periodicity_std: float


@dataclasses.dataclass(frozen=True, eq=False)
class FixedPoints(Record):
    """The distinct fixed points of a cell map's periodic cells
    ([`cellmap_fixed_points`][]; fields also read as keys, as in the JSON of
    `jaxwalk refine FOLDER --json`): `walker`, `per`, `candidates` (cells
    refined: one per gait of the map, a second where the first fails),
    `converged` (gaits whose Newton converged), `tol`, `gaits`: one dict per
    distinct fixed point (`cells`, `residual`, `section_state`, `multipliers`,
    `moduli`, `stable`, `speed`, `step_length`, `step_period`), most cells
    first, and `failed`: one dict per map gait whose candidates did not converge
    (`gait_id`, `cells`, `residual`, `newton`: how its Newton ended, as in
    [`FixedPoint`][jaxwalk.FixedPoint])."""

    walker: str
    per: str
    candidates: int
    converged: int
    tol: float
    gaits: list
    failed: list


def refine(model, opts: RolloutOptions, u0, *, iterations: int = 8,
           tol: float = DEFAULT_TOL, progress=None,
           until_first: bool = False) -> NewtonResult:
    """Newton's method on P(u) - u from the candidates `u0 (k, 2 n_q - 1)` (left
    footfalls without the hip's x), all at once, for at most `iterations`
    updates (>= 1), by the one Newton
    ([`newton_pass`][jaxwalk._physics._newton.newton_pass], its stop rule): a
    candidate stops where its residual is below `tol` (converged), has stopped
    halving below 1e-9 between two Newton passes (the map's own noise:
    [`judges_stall`][jaxwalk._studies._section.judges_stall]), is not finite (the map left its
    domain: a fall) or has had its updates; the passes end when every candidate
    has stopped (at most `iterations` + 1), or with `until_first` when one
    candidate has converged (the others' last iterates are then their updates
    from the last pass: starts of one fixed point, checked against it, need no
    pass more). Once every running candidate's Jacobian was evaluated close to
    the fixed point, the passes are the chord method's (P alone, without its
    derivatives, the update from that Jacobian) for as long as each cuts every
    residual enough, and Newton's for the rest of the solve once one does not
    ([`chord_next`][jaxwalk._studies._section.chord_next]: the rule).
    Each pass is one compiled program
    called from here (progress between passes); it serves any number of
    iterations, any `tol`, and any number of candidates up to the same power of
    two (at least 2; the last is repeated to fill it); `progress(message)` hears
    of each pass (default: the logger `"jaxwalk"` at INFO).

    Returns a [`NewtonResult`][jaxwalk.NewtonResult]; a ValueError for
    `iterations` < 1, a `tol` that is not positive or a start that is not
    finite."""
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"iterations = {iterations!r}: must be an integer >= 1")
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol = {tol!r}: must be a positive number")
    width = 2 * model.structure.n_q - 1
    if np.ndim(u0) != 2 or np.shape(u0)[1] != width or np.shape(u0)[0] < 1:
        raise ValueError(f"u0: shape {np.shape(u0)}; wants (k, {width}): k >= 1 left "
                         "footfalls without the hip's x")
    if not np.all(np.isfinite(np.asarray(u0, dtype=float))):
        raise ValueError("u0: every start must be finite")
    progress = progress or LOG.info  # from Python: the logger "jaxwalk", at INFO
    k = int(np.shape(u0)[0])
    # the candidates padded to the program's rows (_pass_args)
    state, topts, targs = _pass_args(opts, u0, tol, iterations)
    lanes = state.y.shape[0]
    norms, last_finite = [], np.array(state.y)
    evals = np.zeros(lanes, dtype=int)  # passes in which each row ran
    if progress is not None:
        progress(f"Newton on {k} candidate(s), at most {iterations} updates "
                 "(the first pass compiles the step map and its derivatives) ...")
    t0 = time.perf_counter()
    kinds = PassKinds()  # which pass next: Newton's, or the chord method's
    for _ in range(iterations + 1):  # every pass stops a row or counts its update
        ran = np.asarray(state.running)
        before = np.asarray(state.residual)
        chord = kinds.chord
        state = jax.device_get((_chord_pass if chord else _newton_pass)(
            model, state, topts, *targs, _stall(kinds.judged)))
        norms.append(state.residual)
        evals += ran
        finite = np.all(np.isfinite(state.y), axis=1)
        last_finite[finite] = state.y[finite]
        if progress is not None:
            shown = state.residual[:k][ran[:k] & np.isfinite(state.residual[:k])]
            worst = f"{shown.max():.1e}" if shown.size else "nan"
            how = "chord" if chord else "Newton"
            progress(f"{how} pass {len(norms) - 1}: largest |P(u) - u| {worst} over "
                     f"{int(ran[:k].sum())} candidate(s) "
                     f"({time.perf_counter() - t0:.1f} s)")
        going = np.asarray(state.running)[:k]
        kinds.ran(np.asarray(state.residual)[:k][going], before[:k][going])
        if not np.any(state.running[:k]) or (
                until_first and np.any(np.asarray(state.code)[:k] == NewtonCode.CONVERGED)):
            break
    hist = np.stack(norms, axis=1)[:k]
    residual = [row[:e] for row, e in zip(hist, evals[:k])]
    code = np.asarray(state.code)[:k]
    jac, figures = (np.asarray(a)[:k] for a in state.aux)
    mult = floquet_multipliers(jac)
    final = np.asarray(state.residual)[:k]
    converged = (code == NewtonCode.CONVERGED)
    stable = converged & np.array([unstable_count(m) == 0 for m in np.abs(mult)])
    return NewtonResult(u=last_finite[:k], residual=residual, final=final, code=code,
                        jacobian=jac, figures=figures, multipliers=mult, stable=stable,
                        converged=converged, tol=float(tol), passes=kinds.kinds)


def refine_tol(cfg) -> float:
    """Newton's tolerance on the config's step map: `refine.tol`."""
    return float((cfg.extra.get("refine") or {}).get("tol", DEFAULT_TOL))


def config_fixed_point(cfg, *, iterations: int = 6, progress=None) -> FixedPoint:
    """Walk the config's initial state into its gait, refine the gait's fixed point
    from its last two footfalls (one mirrored) by Newton's method and report it (a
    [`FixedPoint`][jaxwalk.FixedPoint]). Per cycle (`periodicity.per`), the stride
    map from the last two left footfalls, and the step figures are the cycle's.
    The passes' programs are made ready while the walk runs."""
    model, tol = cfg.model(), refine_tol(cfg)
    prefetch_refine(model, config_step_options(cfg, PERIOD_UNKNOWN), 2)
    gait = walk_to_gait(cfg, "refine a state that reaches a gait", model)
    walk, n = gait.walk, gait.n
    opts = config_step_options(cfg, gait.step_period)
    k_map = map_footfalls(opts)
    perm = mirror_permutation(model.structure)
    if k_map == 1:  # the last two footfalls, the right one mirrored
        rows = [n - 1, n]
    else:  # the last two left footfalls, a cycle apart
        last_left = n if int(walk.section_lead[n]) == 0 else n - 1
        rows = [last_left - 2, last_left]
    secs = np.asarray(walk.section_y[rows])
    leads = np.asarray(walk.section_lead[rows])
    left = np.where(leads[:, None] == 1, secs[:, perm], secs)
    # the two footfalls are starts of one fixed point: Newton stops when one of
    # them has converged, the other's last iterate checked against it
    r = refine(model, opts, left[:, 1:], iterations=iterations, tol=tol,
               progress=progress, until_first=True)
    final = np.where(np.isfinite(r["final"]), r["final"], np.inf)
    best = int(np.argmin(np.where(r["converged"], final, np.inf))
               if np.any(r["converged"]) else np.argmin(final))
    y_star = np.concatenate([[0.0], r["u"][best]])
    speed, length, period = (float(v) for v in r["figures"][best])
    mult = r["multipliers"][best]
    converged = bool(r["converged"][best])
    k = cfg.options.n_check
    steps = np.stack([walk.step_length, walk.step_period, walk.step_speed], -1)[1:n + 1]
    if k_map == 2:  # the cycles ending at each footfall from the second on
        steps = np.asarray(cycle_stats(steps[:-1], steps[1:]))
    speeds = steps[-k:, 2]
    return FixedPoint(
        walker=cfg.walker.name,
        per=opts.per,
        converged=converged,
        newton=NewtonCode(int(r["code"][best])).name.lower(),
        tol=tol,
        residual=[float(v) for v in r["residual"][best]],
        passes=r["passes"][:len(r["residual"][best])],
        speed=speed,
        step_length=length,
        step_period=period,
        section_state=[float(v) for v in y_star],
        multipliers=multiplier_pairs(mult),
        moduli=[float(abs(z)) for z in mult],
        stable=bool(r["stable"][best]) if converged else None,
        footfalls_agree=bool(np.abs(r["u"][0] - r["u"][1]).max() < 1e-9),
        periodicity_std=float(np.std(speeds)),
    )


def gait_candidates(arrays: dict, ys: np.ndarray, cells: np.ndarray, per_gait: int):
    """{gait id: up to `per_gait` cells of that gait, nearest the group's centre
    first}: `cells` the periodic cells, `ys (len(cells), n)` their left footfalls,
    the groups the cell map's `gait_id`."""
    ids = np.asarray(arrays["gait_id"]).reshape(-1)[cells]
    out = {}
    for gid in np.unique(ids):
        rows = np.flatnonzero(ids == gid)
        centre = np.median(ys[rows], axis=0)
        scale = 1.0 + np.abs(centre)
        dist = np.max(np.abs(ys[rows] - centre) / scale, axis=1)
        out[int(gid)] = rows[np.argsort(dist, kind="stable")][:per_gait]
    return out


def cellmap_fixed_points(cfg, arrays: dict, *, iterations: int = 6,
                         tol: float = 1e-6, progress=None) -> FixedPoints:
    """Refine one candidate per gait of a cell map (`arrays` as
    `jaxwalk._studies._cellmap.load_result` gives them): the periodic cell nearest
    the centre of each gait's cells, and a second one where the first does not
    converge; merge the fixed points that agree to `tol` (max-norm, relative to
    1 + |u|) and return their
    [`FixedPoints`][jaxwalk._studies._stepmap.FixedPoints]. Newton's tolerance is
    `refine.tol`. Per cycle (`periodicity.per`) the stride map's fixed points, a
    gait and its mirror image merged, and the step figures are the cycle's."""
    model = cfg.model()
    perm = mirror_permutation(model.structure)
    flat = {k: np.asarray(v).reshape(-1, *np.shape(v)[np.ndim(arrays["outcome"]):])
            for k, v in arrays.items() if k in ("outcome", "section_state", "n_steps",
                                                 "gait_period", "gait_id")}
    cells = np.flatnonzero(flat["outcome"] == PERIODIC)
    if cells.size == 0:
        raise ConfigError("the cell map has no periodic cell to refine")
    ys = left_footfalls(model.structure, flat["section_state"][cells],
                        flat["n_steps"][cells])
    opts = config_step_options(cfg, float(np.nanmax(flat["gait_period"][cells])))
    k_map = map_footfalls(opts)
    newton_tol = refine_tol(cfg)
    picks = gait_candidates(flat, ys, cells, 2)
    sizes = {gid: int(np.sum(flat["gait_id"][cells] == gid)) for gid in picks}
    done: dict = {}  # gait id -> (u, residual, multipliers, stable, figures)
    failed: dict = {}
    n_refined = 0
    for round_ in (0, 1):
        todo = [(gid, rows[round_]) for gid, rows in picks.items()
                if gid not in done and len(rows) > round_]
        if not todo:
            break
        if progress is not None and round_ == 1:
            progress(f"{len(todo)} gait(s) did not converge from their first "
                     "candidate: trying a second cell of each")
        n_refined += len(todo)
        r = refine(model, opts, ys[[row for _, row in todo], 1:], iterations=iterations,
                   tol=newton_tol, progress=progress)
        for j, (gid, _) in enumerate(todo):
            if r["converged"][j]:
                done[gid] = (r["u"][j], r["final"][j], r["multipliers"][j],
                             bool(r["stable"][j]), r["figures"][j])
                failed.pop(gid, None)
            else:
                failed[gid] = (float(r["final"][j]), int(r["code"][j]))

    def same(u, ref):
        return np.all(np.abs(u - ref) <= tol * (1.0 + np.abs(ref)))

    groups: list[list[int]] = []
    for gid in done:
        for g in groups:
            if same(done[gid][0], done[g[0]][0]):
                g.append(gid)
                break
        else:
            groups.append([gid])
    if k_map == 2:
        # a right footfall mirrored starts the stride map on the gait's mirror
        # image: merge a fixed point with the mirrored middle footfall of another
        runs = {g[0]: jax.device_get(simulate(model, jnp.asarray(
            np.concatenate([[0.0], done[g[0]][0]])), opts, DSLF)) for g in groups}
        merged: list[list[int]] = []
        for g in groups:
            for h in merged:
                twin = np.asarray(runs[h[0]].section_y[1])[perm][1:]
                if same(done[g[0]][0], twin):
                    h.extend(g)
                    break
            else:
                merged.append(list(g))
        groups = merged
    gaits = []
    for g in groups:
        u, residual, mult, stable, figures = done[g[0]]
        speed, length, period = (float(v) for v in figures)
        gaits.append({
            "cells": sum(sizes[gid] for gid in g), "residual": float(residual),
            "section_state": [float(v) for v in np.concatenate([[0.0], u])],
            "multipliers": multiplier_pairs(mult),
            "moduli": [float(abs(z)) for z in mult], "stable": stable,
            "speed": speed, "step_length": length, "step_period": period,
        })
    gaits.sort(key=lambda d: d["cells"], reverse=True)
    return FixedPoints(
        walker=cfg.walker.name, per=opts.per,
        candidates=n_refined,
        converged=len(done), tol=newton_tol, gaits=gaits,
        failed=[{"gait_id": gid, "cells": sizes[gid], "residual": res,
                 "newton": NewtonCode(code).name.lower()}
                for gid, (res, code) in sorted(failed.items())])
