r"""Newton's method on the step map with parameters (`_section.parametric_map`):
in u at fixed parameters, or bordered by a tangent ([`newton_correct`][]), the
corrector of the continuation of a gait in a parameter and of the gradient
design; the first fixed point they start from, and the tolerance a noisy map
allows.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._config import ConfigError
from .._physics._newton import NewtonCode
from ._section import PassKinds, map_tolerances
from ._stepmap import no_fixed_point

NOISE_MAX = 1e-3  # a residual floor above this is no fixed point at all


def noisy_tolerance(cfg, floor: float, progress=None) -> float:
    """Newton's tolerance on a step map that is smooth only to `floor` (its
    residual stalls there: the integration tolerance's doing), 3 x the floor."""
    tol = 3.0 * floor
    if progress:
        progress(f"the step map is smooth to about {floor:.1e} at refine.rtol = "
                 f"{map_tolerances(cfg)[0]:g}: Newton stops at |P(u) - u| < {tol:.1e} "
                 "(tighten refine.rtol and refine.atol for sharper fixed points)")
    return tol


def no_convergence(cfg, residual: float, tol: float) -> str:
    """The error of a fixed point that Newton cannot sharpen from the config's
    gait ([`no_fixed_point`][])."""
    return no_fixed_point(cfg, f"{cfg.path}: from the config's gait", residual, tol)


def first_fixed_point(cfg, solve, seen: dict, progress=None):
    """A study's first Newton solve, `solve()` (reading its tolerance from
    `seen["tol"]`), with one retry at the map's noise floor ([`noisy_tolerance`][],
    stored in `seen["tol"]`) where it fails with its smallest residual below
    `NOISE_MAX`. Returns the solve's result; a ConfigError where none is found."""
    sol = solve()
    if sol is None and seen["best"] < NOISE_MAX:
        seen["tol"] = noisy_tolerance(cfg, seen["best"], progress)
        sol = solve()
    if sol is None:
        raise ConfigError(no_convergence(cfg, seen["residual"], seen["tol"]))
    return sol


@dataclasses.dataclass(frozen=True)
class Correction:
    """A converged Newton solve on a [`parametric_map`][]: `z` the solution (the
    last iterate with its update; where a noise floor's tolerance was adopted,
    the iterate that met it), and at the last iterate evaluated `f` (F), `jac`
    (dF/dz), `g` (the metrics), `jg` (dg/dz), `residual` (|F|, or of the
    bordered system), `iterations` (updates before that iterate) and `tol` (the
    tolerance it met)."""

    z: np.ndarray
    f: np.ndarray
    jac: np.ndarray
    g: np.ndarray
    jg: np.ndarray
    residual: float
    iterations: int
    tol: float


def newton_correct(pmap, zp, tangent, tol: float, newton_max: int, seen: dict,
                   on_stall=None) -> Correction | None:
    """The one Newton ([`newton_pass`][jaxwalk._physics._newton.newton_pass], pass
    by pass) on a [`ParametricMap`][jaxwalk._studies._section.ParametricMap]
    `pmap` from `zp`: on F(z) = 0 and `tangent` . (z - zp) = 0 (continuation's
    corrector, the bordered system), or, with `tangent` None, on F(u; s) = 0
    with the parameters s held at `zp`'s (the same compiled program). Returns
    the [`Correction`][] once the residual is below `tol`, or None (not finite,
    still above `tol` after `newton_max` updates, or stalled: no longer halving
    below `NOISE_MAX` between two Newton passes,
    [`judges_stall`][jaxwalk._studies._section.judges_stall]).

    Near the solution the passes are chord passes (the map alone, the last
    Newton pass's Jacobians reused: [`chord_next`][jaxwalk._studies._section.chord_next]),
    so the Correction's `jac` and `jg` are those of the last iterate a Newton
    pass evaluated.

    `seen` keeps count across calls: `residual` (the latest), `best` (the
    smallest) and `evaluations` (of the map: with its Jacobians, or alone in a
    chord pass). Where the
    residual stalls, `on_stall(tol)` (if given) returns the tolerance to use from
    then on (the map's noise floor: [`noisy_tolerance`][]); the stalled iterate
    is converged if below it."""
    zp = np.asarray(zp, dtype=float)
    state = pmap.start(zp)
    evaluations = 0
    kinds = PassKinds()
    for _ in range(newton_max + 1):  # every pass stops the solve or counts an update
        before = np.asarray(state.residual)
        state = pmap.newton_pass(state, zp, tangent, tol, newton_max,
                                 NOISE_MAX if kinds.judged else 0.0, chord=kinds.chord)
        evaluations += 1
        kinds.ran(state.residual, before)
        if not bool(state.running[0]):
            break
    seen["evaluations"] = seen.get("evaluations", 0) + evaluations
    res = seen["residual"] = float(state.residual[0])
    seen["best"] = min(seen.get("best", math.inf), float(state.best[0]))
    code = int(state.code[0])
    if code == NewtonCode.STALLED and on_stall is not None:
        tol = on_stall(tol)
        code = NewtonCode.CONVERGED if res < tol else code
    if code != NewtonCode.CONVERGED:
        return None
    big_f, big_j, g, jg = (np.asarray(a[0]) for a in state.aux)
    return Correction(np.asarray(state.y[0]), big_f, big_j, g, jg, res, evaluations - 1,
                      tol)
