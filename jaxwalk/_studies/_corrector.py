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
from ._section import map_tolerances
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
    """A converged Newton solve on a [`parametric_map`][]: `z`, and there `f` (F),
    `jac` (dF/dz), `g` (the metrics), `jg` (dg/dz), `residual` (|F|),
    `iterations` (updates made) and `tol` (the tolerance it met)."""

    z: np.ndarray
    f: np.ndarray
    jac: np.ndarray
    g: np.ndarray
    jg: np.ndarray
    residual: float
    iterations: int
    tol: float


def newton_correct(step_map, zp, tangent, tol: float, newton_max: int, seen: dict,
                   on_stall=None) -> Correction | None:
    """Newton's method on a [`parametric_map`][] from `zp`: on F(z) = 0 and
    `tangent` . (z - zp) = 0 (continuation's corrector, the bordered system), or,
    with `tangent` None, on F(u; s) = 0 in u with the parameters s of `zp` fixed
    (dF/du alone). Returns the [`Correction`][] once |F| < `tol`, or None (not
    finite, singular, or still above `tol` after `newton_max` updates).

    `seen` keeps count across calls: `residual` (the latest |F|), `best` (the
    smallest) and `evaluations` (of the map, each with its Jacobians). Where a
    residual fails to halve, `on_stall(tol)` (if given) returns the tolerance to
    use from then on (the map's noise floor: [`noisy_tolerance`][])."""
    z, n, previous = np.array(zp, dtype=float), None, math.inf
    for k in range(newton_max + 1):
        fz, jac, g, jg = step_map(z)
        n = fz.size
        seen["evaluations"] = seen.get("evaluations", 0) + 1
        res = seen["residual"] = float(np.linalg.norm(fz))
        seen["best"] = min(seen.get("best", math.inf), res)
        if not (math.isfinite(res) and np.all(np.isfinite(jac))
                and np.all(np.isfinite(jg))):
            return None
        if on_stall is not None and res > 0.5 * previous:
            tol = on_stall(tol)
        if res < tol:
            return Correction(z, fz, jac, g, jg, res, k, tol)
        if k == newton_max:
            return None
        previous = res
        try:
            if tangent is None:  # dF/du = dP/du - I
                z[:n] = z[:n] - np.linalg.solve(jac[:, :n], fz)
            else:
                a = np.vstack([jac, tangent[None]])
                b = np.concatenate([-fz, [-(tangent @ (z - zp))]])
                z = z + np.linalg.solve(a, b)
        except np.linalg.LinAlgError:
            return None
    return None
