r"""Gait design by optimisation (the study's gait design of Example 2).

The objective of the study, for design variables x (for the flat-foot walker
gamma, k_a, k_h):

$$f(x) = (l_{step} - l^*)^2 + (T_{step} - T^*)^2 + w\, \gamma_{deg},$$

$f$ = the penalty (100) where no stable periodic gait is found. The targets,
weight, penalty and the variables with their bounds are the config's
`[optimize]` section.

- **Nelder-Mead** ([`nelder_mead`][], scipy's, with the bounds): each evaluation
  finds the gait at x as the study does, by its continuation scheme from the
  nearest solved point (rollouts; [`jaxwalk._studies._continuation.study_walk`][]); every
  point solved on the way joins the known solutions.
- **Gradient** ([`gradient_design`][]): the gait at x is the fixed point
  $u^*(x)$ of the step map, found by Newton's method from the previous one. Its
  metrics $g = (l, T)$ depend on x directly and through $u^*$; the derivative
  follows from the implicit function theorem,
  $\mathrm{d}u^*/\mathrm{d}x = -(\partial_u P - I)^{-1}\, \partial_x P$, with every
  partial derivative from one `jax.jacfwd` through the rollout. The objective is
  a sum of squares plus a linear term, so the step is Levenberg-Marquardt's
  (Gauss-Newton with an adaptive damping, in variables scaled to the bounds,
  projected onto them): a handful of iterations where a first-order method
  would need hundreds, each of which costs a fixed-point solve. A fixed point
  that Newton cannot reach from the previous one (a large step) is approached by
  the study's walk first. The optimum's Floquet multipliers say whether its gait
  is stable.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .. import _io
from .._config import ConfigError, check_values, resolve_param
from ._continuation import sensitivity, study_walk
from ._corrector import NOISE_MAX, first_fixed_point, newton_correct, noisy_tolerance
from ._floquet import map_multipliers, multiplier_pairs, unstable_count
from ._record import Record
from ._section import (
    config_step_options,
    parametric_map,
    prefetch_parametric_map,
    walk_to_gait,
)

KNOWN_GAIT = "the gait design starts from a known gait"


@dataclasses.dataclass(frozen=True, eq=False)
class DesignResult(Record):
    """What [`nelder_mead`][jaxwalk.nelder_mead] found (fields also read as keys, as
    in the JSON file of `jaxwalk optimize`).

    - `walker`, `method` (`"nelder-mead"` or `"gradient"`).
    - `path`: every new best point, a dict each: `x` (the design, by name),
      `objective`, `step_length`, `step_period` (None where no gait was found),
      `evaluations` (so far), `wall_s` (since the start).
    - `optimum`: the best point (the path's last); `found`: it has a gait.
    - `evaluations`: objective evaluations (the gradient method: step-map
      evaluations, with their Jacobians or, in the corrector's chord passes,
      without); `rollouts`: the study walks' rollouts;
      `wall_s`: the whole time (s).
    """

    walker: str
    method: str
    path: list
    optimum: dict
    evaluations: int
    rollouts: int
    wall_s: float
    found: bool

    def save(self, stem: str) -> list[str]:
        """Write `stem.json` (all of it) and `stem.csv` (the path: one row per new
        best point), each whole or not at all; returns the paths."""
        names = list(self.path[0]["x"])
        return _io.write_table_and_json(
            stem, ["evaluations", *names, "objective", "step_length", "step_period",
                   "wall_s"],
            [[p["evaluations"], *p["x"].values(), p["objective"], p["step_length"],
              p["step_period"], p["wall_s"]] for p in self.path], self)


@dataclasses.dataclass(frozen=True, eq=False)
class GradientDesignResult(DesignResult):
    """What [`gradient_design`][jaxwalk.gradient_design] found: the fields of
    [`DesignResult`][jaxwalk.DesignResult] plus `gradient` (df/dx at the optimum,
    by name), `multipliers` (the optimum's gait's Floquet multipliers as [re, im]
    pairs), `stable`, `tol` (Newton's tolerance on |P(u) - u|, raised to the
    map's noise floor where it stalled above the one asked for) and
    `section_state` (the optimum's gait at its left footfall, hip at x = 0)."""

    gradient: dict
    multipliers: list
    stable: bool
    tol: float
    section_state: list


@dataclasses.dataclass(frozen=True)
class Problem:
    """The `[optimize]` section, checked: parameter `names` (section.key),
    `keys`, bounds `lo`, `hi`, start `x0`, targets and weights."""

    names: tuple
    keys: tuple
    lo: np.ndarray
    hi: np.ndarray
    x0: np.ndarray
    step_length: float
    step_period: float
    stride: bool
    slope_weight: float
    penalty: float
    max_evals: int
    iterations: int
    per_cycle: bool = False  # periodicity.per = "cycle": the figures are a stride's

    @property
    def steps(self) -> float:
        """Steps per target length and period, over the gait's figures: 2 when the
        targets are a stride's and the figures a step's (a period-one gait's two
        steps are alike), else 1 (with `per_cycle` the figures are a stride's)."""
        return 2.0 if self.stride and not self.per_cycle else 1.0

    def residuals(self, length, period) -> np.ndarray:
        """(length, period) of `steps` steps of one step's `length` and `period`,
        less the targets."""
        return self.steps * np.array([length, period]) - np.array(
            [self.step_length, self.step_period])

    def objective(self, x, length, period) -> float:
        """f at x for a gait of one step's `length` and `period`."""
        slope = dict(zip(self.keys, x)).get("slope_deg", 0.0)
        return float(np.sum(self.residuals(length, period) ** 2)
                     + self.slope_weight * slope)


def design_problem(cfg) -> Problem:
    """Read and check the config's `[optimize]` section."""
    opt = cfg.extra.get("optimize", {})
    per_cycle = cfg.options.per == "cycle"
    if per_cycle and not opt.get("stride"):
        raise ConfigError("optimize.stride = false with periodicity.per = \"cycle\": a "
                          "gait of two different footfalls has no one step to aim at; "
                          "set optimize.stride = true (the targets a stride's)")
    variables = opt.get("variables") or {}
    if not variables:
        raise ConfigError("optimize.variables: no design variables; give a table "
                          "such as { slope_deg = { lo = 1.0, hi = 3.0 } }")
    names, keys, lo, hi = [], [], [], []
    for name, b in variables.items():
        where = f"optimize.variables.{name}"
        sec, key, _ = resolve_param(cfg, name, where + ":")
        if not isinstance(b, dict) or set(b) != {"lo", "hi"}:
            raise ConfigError(f"{where} = {b!r}: must be {{ lo = ..., hi = ... }}")
        a, c = b["lo"], b["hi"]
        for v in (a, c):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"{where} = {b!r}: lo and hi must be finite numbers")
        if a >= c:
            raise ConfigError(f"{where}: lo = {a} must be < hi = {c}")
        x0 = float(cfg.params[key])
        if not a <= x0 <= c:
            raise ConfigError(f"{where}: the config's {sec}.{key} = {x0} is outside "
                              f"[{a}, {c}]")
        if f"{sec}.{key}" in names:
            raise ConfigError(f"{where}: {sec}.{key} given twice")
        names.append(f"{sec}.{key}")
        keys.append(key)
        lo.append(float(a))
        hi.append(float(c))
    # every corner of the box must be a valid config (ranges are intervals, the
    # cross checks linear: the whole box is then valid)
    for corner in np.array(np.meshgrid(*zip(lo, hi))).reshape(len(keys), -1).T:
        check_values(cfg, dict(zip(names, map(float, corner))), "optimize.variables:")
    return Problem(
        names=tuple(names), keys=tuple(keys), lo=np.array(lo), hi=np.array(hi),
        x0=np.array([float(cfg.params[k]) for k in keys]),
        step_length=float(opt["step_length"]), step_period=float(opt["step_period"]),
        stride=bool(opt["stride"]),
        slope_weight=float(opt["slope_weight"]), penalty=float(opt["penalty"]),
        max_evals=int(opt["max_evals"]), iterations=int(opt["iterations"]),
        per_cycle=per_cycle,
    )


def _entry(prob, x, f, length, period, evals, t0, **more):
    return {"x": dict(zip(prob.names, map(float, x))), "objective": float(f),
            "step_length": length, "step_period": period, "evaluations": evals,
            "wall_s": time.perf_counter() - t0, **more}


# -- Nelder-Mead over the study's walks ------------------------------------------------


def nelder_mead(cfg, prob: Problem | None = None, *, progress=None) -> DesignResult:
    """Minimise the objective with Nelder-Mead (scipy, bounded), each evaluation a
    study walk from the nearest known gait; returns a
    [`DesignResult`][jaxwalk.DesignResult]."""
    from scipy.optimize import minimize

    prob = prob or design_problem(cfg)
    t0 = time.perf_counter()
    r = np.array([sensitivity(cfg, k, x) for k, x in zip(prob.keys, prob.x0)])
    y0 = walk_to_gait(cfg, KNOWN_GAIT).left_footfall
    known = [(prob.x0.copy(), y0)]
    state = {"evals": 0, "rollouts": 0, "best": math.inf}
    path = []

    def f(x):
        x = np.clip(np.asarray(x, float), prob.lo, prob.hi)
        state["evals"] += 1
        near = min(known, key=lambda k: float(np.linalg.norm(r * (k[0] - x))))
        walk = study_walk(cfg, prob.keys, near[0], near[1], x, r)
        state["rollouts"] += len(walk)
        for p in walk:
            if p["outcome"] == "periodic":
                known.append((np.asarray(p["x"]), p["y"]))
        last = walk[-1]
        if last["outcome"] != "periodic":
            val, length, period = prob.penalty, None, None
        else:
            length, period = last["step_length"], last["step_period"]
            val = prob.objective(x, length, period)
        if val < state["best"]:
            state["best"] = val
            path.append(_entry(prob, x, val, length, period, state["evals"], t0))
            if progress:
                progress(f"evaluation {state['evals']}: f = {val:.6g} at "
                         + ", ".join(f"{n} = {v:.6g}" for n, v in zip(prob.names, x)))
        return val

    span = prob.hi - prob.lo
    simplex = [prob.x0]
    for i in range(len(prob.x0)):  # 5 % of the range along each variable, inwards
        x = prob.x0.copy()
        step = 0.05 * span[i]
        x[i] = x[i] + step if x[i] + step <= prob.hi[i] else x[i] - step
        simplex.append(x)
    minimize(f, prob.x0, method="Nelder-Mead", bounds=list(zip(prob.lo, prob.hi)),
             options={"maxfev": prob.max_evals, "initial_simplex": np.array(simplex),
                      "xatol": 1e-4 * float(span.min()), "fatol": 1e-10})
    best = path[-1]
    return DesignResult(walker=cfg.walker.name, method="nelder-mead", path=path,
                        optimum=best, evaluations=state["evals"],
                        rollouts=state["rollouts"], wall_s=time.perf_counter() - t0,
                        found=best["step_length"] is not None)


# -- gradient through the differentiable fixed point -----------------------------------


def gradient_design(cfg, prob: Problem | None = None, *, tol: float = 1e-10,
                    newton_max: int = 8, progress=None) -> GradientDesignResult:
    """Minimise the objective by Levenberg-Marquardt on the fixed point's
    metrics with implicit-function derivatives (module doc); returns a
    [`GradientDesignResult`][jaxwalk.GradientDesignResult]."""
    prob = prob or design_problem(cfg)
    t0 = time.perf_counter()
    # the fixed point's program made ready while the walk runs
    prefetch_parametric_map(cfg, prob.keys, prob.lo, prob.hi - prob.lo, tangent=False)
    gait = walk_to_gait(cfg, KNOWN_GAIT)
    y0, period = gait.left_footfall, gait.step_period
    step_map = parametric_map(cfg, prob.keys, prob.lo, prob.hi - prob.lo,
                              config_step_options(cfg, period))

    n = y0.size - 1
    span = prob.hi - prob.lo
    r = np.array([sensitivity(cfg, k, x) for k, x in zip(prob.keys, prob.x0)])
    # `evaluations`, `residual`, `best`: newton_correct's count across solves
    state = {"evaluations": 0, "rollouts": 0, "residual": math.nan, "best": math.inf,
             "tol": tol}
    w = np.array([prob.slope_weight * span[i] if k == "slope_deg" else 0.0
                  for i, k in enumerate(prob.keys)])  # d(w gamma)/ds

    def stalled(current):
        # Newton stopped converging below NOISE_MAX: the map's noise floor
        # (integration tolerance). Adopt its tolerance now rather than after a
        # failed solve, a study walk and another failed solve.
        if state["tol"] == tol and state["best"] < NOISE_MAX:
            state["tol"] = noisy_tolerance(cfg, state["best"], progress)
        return state["tol"]

    def solve(u, s):
        """Newton on P(u; s) = u from u at fixed s: the Correction, or None."""
        return newton_correct(step_map, np.concatenate([u, s]), None, state["tol"],
                              newton_max, state, on_stall=stalled)

    def at(s, u_from, x_from):
        sol = solve(u_from, s)
        if sol is None:  # too far for Newton: the study's walk, then Newton
            x = prob.lo + span * s
            walk = study_walk(cfg, prob.keys, x_from, np.concatenate([[0.0], u_from]),
                              x, r)
            state["rollouts"] += len(walk)
            if walk[-1]["outcome"] != "periodic":
                return None
            sol = solve(walk[-1]["y"][1:], s)
        if sol is None:
            return None
        u, jf, g, jg = sol.z[:n], sol.jac, sol.g[1:], sol.jg[1:]  # g: length, period
        du_ds = -np.linalg.solve(jf[:, :n], jf[:, n:])  # (dP/du - I)^-1 dP/ds
        dg_ds = jg[:, n:] + jg[:, :n] @ du_ds  # total derivative (implicit function)
        res = prob.residuals(g[0], g[1])
        x = prob.lo + span * s
        f = prob.objective(x, g[0], g[1])
        dg_ds = prob.steps * dg_ds
        grad = 2.0 * dg_ds.T @ res + w
        return {"u": u, "s": s, "x": x, "f": f, "g": g, "res": res, "jr": dg_ds,
                "grad": grad, "jac": jf}

    s = (prob.x0 - prob.lo) / span
    cur = first_fixed_point(cfg, lambda: at(s, y0[1:], prob.x0), state, progress)
    path = [_entry(prob, cur["x"], cur["f"], float(cur["g"][0]), float(cur["g"][1]),
                   state["evaluations"], t0)]

    def on_step(it, point):
        path.append(_entry(prob, point["x"], point["f"], float(point["g"][0]),
                           float(point["g"][1]), state["evaluations"], t0))
        if progress:
            progress(f"iteration {it + 1}: f = {point['f']:.6g} at " + ", ".join(
                f"{nm} = {v:.6g}" for nm, v in zip(prob.names, point["x"])))

    cur = _levenberg_marquardt(at, cur, prob.iterations, on_step)
    m = map_multipliers(cur["jac"][:, :n])
    return GradientDesignResult(
        walker=cfg.walker.name, method="gradient", path=path, optimum=path[-1],
        evaluations=state["evaluations"], rollouts=state["rollouts"],
        wall_s=time.perf_counter() - t0, found=True,
        gradient=dict(zip(prob.names, map(float, cur["grad"] / span))),
        multipliers=multiplier_pairs(m), stable=unstable_count(m) == 0, tol=state["tol"],
        section_state=[0.0, *map(float, cur["u"])])


def _levenberg_marquardt(at, cur: dict, iterations: int, on_step) -> dict:
    """Levenberg-Marquardt steps on the objective in the scaled variables s
    (projected onto [0, 1]) from the point `cur`, a point being `at(s, u_from,
    x_from)`'s dict (None where no fixed point was found); `on_step(k, point)`
    hears of each accepted step. Returns the last point: where no step lowers the
    objective, the free gradient vanishes, or a step is below 1e-5 of the bounds'
    width (the fixed points are only as smooth as the integration tolerance).

    A minimiser, not a root finder: each point's fixed point comes from the one
    Newton ([`newton_correct`][jaxwalk._studies._corrector.newton_correct]).
    Written here rather than `optimistix.LevenbergMarquardt`, which needs an
    objective it can trace: this one runs on the host (a point Newton cannot
    reach falls back to the study's walk), and its variables are projected
    onto their bounds."""
    mu = 1e-3 * float(np.trace(2 * cur["jr"].T @ cur["jr"])) + 1e-12
    for it in range(iterations):
        h = 2.0 * cur["jr"].T @ cur["jr"]
        step = None
        for _ in range(12):
            ds = -np.linalg.solve(h + mu * np.eye(h.shape[0]), cur["grad"])
            s_new = np.clip(cur["s"] + ds, 0.0, 1.0)
            if np.linalg.norm(s_new - cur["s"]) < 1e-12:
                break
            new = at(s_new, cur["u"], cur["x"])
            if new is not None and new["f"] < cur["f"]:
                step = new
                mu = max(mu / 3.0, 1e-15)
                break
            mu *= 4.0
        if step is None:
            break
        moved = float(np.linalg.norm(step["s"] - cur["s"]))
        cur = step
        on_step(it, cur)
        free = ~(((cur["s"] <= 0) & (cur["grad"] > 0)) | ((cur["s"] >= 1) & (cur["grad"] < 0)))
        if np.linalg.norm(cur["grad"][free]) < 1e-9 or moved < 1e-5:
            break
    return cur
