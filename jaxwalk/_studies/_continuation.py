r"""Continuation of a gait in one model parameter.

Two methods, both started from the config's own gait (its initial state walked to
periodicity):

- **The study's scheme** ([`study_continuation`][], the study's second search step). Parameters are
  scaled by sensitivities, $x' = \mathrm{diag}(R)\, x$. From the known solution
  $x_{src}$ nearest the target $x_{dst}$ in the scaled space (distance $d$), a
  target with $d \le 1$ is rolled out from $x_{src}$'s periodic state at the left
  footfall; otherwise $n_x = \lceil d \rceil + 1$ evenly spaced points from
  $x_{src}$ to $x_{dst}$ are rolled out in turn, each from the previous point's
  periodic state. A point whose rollout does not become periodic ends the walk:
  the target is declared to have no stable periodic gait. Each point is a rollout
  of the same compiled program (the parameter is a traced value).
- **Pseudo-arclength continuation** ([`arclength_continuation`][]): the branch of
  fixed points $F(u, w) = P(u; \lambda(w)) - u = 0$ of the step map of
  [`jaxwalk._studies._section`][], $\lambda = \lambda_0 + (\lambda_{dst} - \lambda_0)\, w$
  (so that the target is $w = 1$), followed as a curve in $(u, w)$: the predictor
  steps by `ds` along the tangent $t$ (the null vector of $\partial F / \partial
  (u, w)$, oriented as the previous one), the corrector runs Newton's method on
  $F = 0$ and $t \cdot (z - z_{pred}) = 0$, which stays well posed where the branch
  turns back in $\lambda$ (a fold). Derivatives come from `jax.jacfwd` through the
  rollout, parameter column included. The step length adapts (grows after an easy
  correction, halves after a failed one). At every point the Floquet multipliers
  (eigenvalues of $\partial P / \partial u$) are recorded; a change in the number
  of multipliers outside the unit circle is flagged as a **fold** (the multiplier
  crossing at +1; the tangent's $\lambda$ component also changes sign there), a
  **period doubling** (at -1) or a **torus** (Neimark-Sacker, a complex pair). The
  branch ends at the target (a last corrector at $w = 1$ exactly), or when it
  turns back past its start, leaves the parameter's physical range, or cannot be
  corrected at the smallest step.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from .. import _io
from .._config import ConfigError, check_values, resolve_param
from .._sim._rollout import simulate
from .._sim._strategies import DSLF, OUTCOME_NAMES, PERIODIC
from ._checks import check_arclength
from ._corrector import first_fixed_point, newton_correct
from ._floquet import map_multipliers, multiplier_pairs, unstable_count
from ._record import Record
from ._section import (
    config_step_options,
    left_footfall,
    parametric_map,
    prefetch_parametric_map,
    state_footfall,
    walk_to_gait,
)

# The study's sensitivities for the flat-foot walker (the study's continuation step; the slope in
# degrees). Parameters without a listed value get 10 / |x0|: a 10 % change of the
# start value is one unit of scaled distance.
SENSITIVITY = {
    "flatfoot": {"slope_deg": 20.0, "k_h": 0.2, "k_a": 0.1, "k_c": 1e-5, "c_c": 5e-6,
                 "mu_s": 20.0},
}
ANGLE_SENSITIVITY = 20.0  # per degree of slope, for every walker (as the study's)

COLUMNS = ("param", "speed", "step_length", "step_period", "max_modulus", "stable",
           "event")


class Branch(Record):
    """What both continuation methods share: `walker`, `method` (`study` or
    `arclength`), `param`, `start`, `to`, `points` (one dict per point, first the
    start), `reached` (the target has a stable periodic gait), and `save`."""

    def save(self, stem: str) -> list[str]:
        """Write `stem.csv` (the columns of `COLUMNS`, the parameter's column named
        after it; the study's scheme has no multipliers: empty cells) and
        `stem.json` (the whole result), each whole or not at all; returns the
        paths (the picture is `jaxwalk.plots.branch`'s)."""
        return _io.write_table_and_json(
            stem, [self.param if c == "param" else c for c in COLUMNS],
            branch_table(self), self)


@dataclasses.dataclass(frozen=True, eq=False)
class StudyBranch(Branch):
    """What [`study_continuation`][jaxwalk.study_continuation] found (fields also
    read as keys, as in the JSON file of `jaxwalk continue --method study`).

    - `walker`, `method` (`"study"`), `param`, `start`, `to`: the parameter and
      its start and target values.
    - `sensitivity`: the parameter's R; `distance`: |R (to - start)|, the scaled
      distance walked.
    - `points`: one dict per point (`param`, `outcome`, `steps`, `speed`,
      `step_length`, `step_period`), first the start.
    - `reached`: the target has a stable periodic gait; `failed_at`: the first
      point without one, or None.
    - `per`: `"footfall"`, or `"cycle"` (`periodicity.per`): then `speed`,
      `step_length` and `step_period` are a gait cycle's (two footfalls).
    """

    walker: str
    method: str
    param: str
    start: float
    to: float
    sensitivity: float
    distance: float
    points: list
    reached: bool
    failed_at: float | None
    per: str = "footfall"


@dataclasses.dataclass(frozen=True, eq=False)
class ArclengthBranch(Branch):
    """What [`arclength_continuation`][jaxwalk.arclength_continuation] found (fields
    also read as keys, as in the JSON file of `jaxwalk continue`).

    - `walker`, `method` (`"arclength"`), `param`, `start`, `to`: the parameter
      and its start and target values.
    - `points`: one dict per point: `param`, `speed`, `step_length`,
      `step_period`, `residual`, `multipliers` as [re, im] pairs, `max_modulus`
      (the flow multiplier left out), `stable`, `event` (fold, period doubling,
      torus, or None: the change between the previous point and this one),
      `section_state`.
    - `reached`: the branch got to the target; `end`: why the branch ended;
      `events`: the events' parameter values and kinds; `tol`: the corrector's
      tolerance on |F| (raised to the map's noise floor where Newton stalled
      above the one asked for).
    - `per`: `"footfall"` (the step map), or `"cycle"` (`periodicity.per`: the
      stride map of two footfalls, whose fixed points include period-two gaits;
      `step_length`, `step_period` and the speed are then a stride's, and the
      multipliers the stride map's).
    """

    walker: str
    method: str
    param: str
    start: float
    to: float
    points: list
    reached: bool
    end: str
    events: list
    tol: float
    per: str = "footfall"


@dataclasses.dataclass(frozen=True)
class Target:
    """A continuation target, checked against the walker: `section.key` of the
    parameter, its `key` in the flat parameter dict, start and target values."""

    name: str
    key: str
    start: float
    to: float
    spec: object


def parameter_target(cfg, name: str, to: float) -> Target:
    """Check that `name` (`key` or `section.key`) is a continuous parameter of the
    config's walker and that `to` is a valid value of it (every check of the config
    loader applies); a [`ConfigError`][jaxwalk.ConfigError] says what is wrong."""
    sec, key, spec = resolve_param(cfg, name)
    if not math.isfinite(to):
        raise ConfigError(f"--to {to}: must be a finite number")
    start = float(cfg.params[key])
    check_values(cfg, {f"{sec}.{key}": float(to)}, "--param")
    if to == start:
        raise ConfigError(f"--to {to}: equals the config's {sec}.{key}; nothing to "
                          "continue")
    return Target(name=f"{sec}.{key}", key=key, start=start, to=float(to), spec=spec)


def _valid(target: Target, value: float) -> bool:
    check = target.spec.check
    return bool(check(value)) if check is not None else True


KNOWN_GAIT = "continuation starts from a known gait"


def _with(cfg, values: dict):
    """The model with `values` ({key: value}, traced or not) in place."""
    p = dict(cfg.params)
    p.update(values)
    return cfg.walker.build(p, cfg.strategies)


# -- the study's scheme ----------------------------------------------------------------


def sensitivity(cfg, key: str, start: float, given: float | None = None) -> float:
    """R of the parameter `key` (config value `start`): `given`, else the study's
    value, else 10 / |start|."""
    if given is not None:
        if not (math.isfinite(given) and given > 0):
            raise ConfigError(f"--sensitivity {given}: must be > 0")
        return float(given)
    table = SENSITIVITY.get(cfg.walker.name, {})
    if key in table:
        return table[key]
    if key == "slope_deg":
        return ANGLE_SENSITIVITY
    return 10.0 / max(abs(start), 1e-12)


def study_walk(cfg, keys, x_src, y_src, x_dst, r, progress=None) -> list[dict]:
    """The study's walk from a solved point (`x_src`, its left-footfall state
    `y_src`) to `x_dst` (values of the parameters `keys`, scaled by `r`): one
    rollout at `x_dst` when the scaled distance is at most 1, else ceil(d) + 1
    evenly spaced points, each rolled out from the previous gait's state; it stops
    at the first point that is not periodic. One dict per point rolled out: `x`,
    `outcome`, `steps`, `speed`, `step_length`, `step_period` (None without a
    gait), `y` (its left footfall)."""
    x_src, x_dst = np.asarray(x_src, float), np.asarray(x_dst, float)
    d = float(np.linalg.norm(np.asarray(r) * (x_dst - x_src)))
    n_x = 1 if d <= 1 else math.ceil(d) + 1
    xs = [x_dst] if n_x == 1 else list(np.linspace(x_src, x_dst, n_x)[1:])
    model = cfg.model()  # for its structure (the mirror): the same at every value
    y, points = np.asarray(y_src, float), []
    for k, x in enumerate(xs):
        walk = jax.device_get(simulate(_with(cfg, dict(zip(keys, map(float, x)))),
                                       jnp.asarray(y), cfg.options, DSLF))
        ok = int(walk.outcome) == PERIODIC
        y = left_footfall(model, walk)
        pt = {"x": [float(v) for v in x], "outcome": OUTCOME_NAMES[int(walk.outcome)],
              "steps": int(walk.n_steps),
              "speed": float(walk.gait_speed) if ok else None,
              "step_length": float(walk.gait_length) if ok else None,
              "step_period": float(walk.gait_period) if ok else None, "y": y}
        points.append(pt)
        if progress:
            progress(f"point {k + 1}/{len(xs)}: "
                     + ", ".join(f"{kk} = {v:.6g}" for kk, v in zip(keys, x))
                     + f": {pt['outcome']} after {pt['steps']} steps"
                     + (f", speed {pt['speed']:.4f} m/s" if ok else ""))
        if not ok:
            break
    return points


def study_continuation(cfg, name: str, to: float, *, sensitivity_value=None,
                       progress=None) -> StudyBranch:
    """The study's scheme from the config's gait to `name = to` (module doc);
    returns a [`StudyBranch`][jaxwalk.StudyBranch]."""
    target = parameter_target(cfg, name, to)
    r = sensitivity(cfg, target.key, target.start, sensitivity_value)
    y = walk_to_gait(cfg, KNOWN_GAIT).left_footfall
    walk = study_walk(cfg, [target.key], [target.start], y, [target.to], [r],
                      progress=progress)
    points = [{"param": p["x"][0], **{k: p[k] for k in (
        "outcome", "steps", "speed", "step_length", "step_period")}} for p in walk]
    ok = walk[-1]["outcome"] == "periodic"
    reached = ok and points[-1]["param"] == target.to
    return StudyBranch(walker=cfg.walker.name, method="study", param=target.name,
                       start=target.start, to=target.to, sensitivity=r,
                       distance=abs(r * (target.to - target.start)), points=points,
                       reached=reached, failed_at=None if ok else points[-1]["param"],
                       per=cfg.options.per)


# -- pseudo-arclength ------------------------------------------------------------------


def _null(jac, previous=None):
    """Unit null vector of the n x (n + 1) matrix, oriented along `previous` (or
    towards the target, w increasing)."""
    t = np.linalg.svd(jac)[2][-1]
    ref = previous if previous is not None else np.eye(jac.shape[1])[-1]
    return -t if float(t @ ref) < 0 else t


def _crossing(m) -> str:
    z = m[np.argmin(np.abs(np.abs(m[:-1]) - 1.0))]
    if abs(z.imag) > 1e-6 * max(abs(z), 1e-300):
        return "torus"
    return "fold" if z.real > 0 else "period doubling"


def _branch_point(target, sol, event, m) -> dict:
    """A point of the branch's result from a corrector solution and its
    multipliers `m`."""
    z, metrics, res = sol.z, sol.g, sol.residual
    lam = target.start + (target.to - target.start) * z[-1]
    return {"param": float(lam), "speed": float(metrics[0]),
            "step_length": float(metrics[1]), "step_period": float(metrics[2]),
            "residual": res, "multipliers": multiplier_pairs(m),
            "max_modulus": float(np.abs(m[:-1]).max()),
            "stable": unstable_count(m) == 0, "event": event,
            "section_state": [0.0, *map(float, z[:-1])]}


def _event(t, t_new, w_new, m, m_prev):
    """What happened between two points: a fold (the tangent's parameter component
    changed sign before the target), a change of stability (period doubling,
    fold or torus by the crossing multiplier), or None."""
    if np.sign(t_new[-1]) != np.sign(t[-1]) and w_new < 1.0:
        return "fold"
    if unstable_count(m) != unstable_count(m_prev):
        return _crossing(m)
    return None


def arclength_continuation(cfg, name: str, to: float, *, ds: float = 0.1,
                           ds_min: float = 1e-3, ds_max: float = 0.3,
                           max_points: int = 100, tol: float = 1e-9,
                           newton_max: int = 6, progress=None,
                           from_state: bool = False) -> ArclengthBranch:
    """Pseudo-arclength continuation of the config's gait to `name = to` (module
    doc). `ds` is the step in (u, w), w the parameter scaled to 0 at the start and 1
    at the target; Newton converges when |F| < `tol`. The branch starts from the
    gait the config's initial state walks into, or with `from_state` from that
    state itself ([`state_footfall`][jaxwalk._studies._section.state_footfall]: a
    left footfall on a gait that walking cannot reach, an unstable one).

    Returns an [`ArclengthBranch`][jaxwalk.ArclengthBranch]."""
    target = parameter_target(cfg, name, to)
    check_arclength(ds, max_points, ds_min, ds_max)
    # the corrector's program made ready while the walk runs
    prefetch_parametric_map(cfg, [target.key], [target.start],
                            [target.to - target.start], tangent=True)
    if from_state:
        y, period = state_footfall(cfg, "--from-state")
    else:
        gait = walk_to_gait(cfg, KNOWN_GAIT)
        y, period = gait.left_footfall, gait.step_period
    opts = config_step_options(cfg, period)
    step_map = parametric_map(cfg, [target.key], [target.start],
                              [target.to - target.start], opts)

    last = {"residual": math.nan, "best": math.inf, "tol": tol}

    def correct(zp, t):
        return newton_correct(step_map, zp, t, last["tol"], newton_max, last)

    e_w = np.eye(y.size)[-1]  # y has n + 1 entries: (x, u); z = (u, w) the same
    z0 = np.concatenate([y[1:], [0.0]])
    sol = first_fixed_point(cfg, lambda: correct(z0, e_w), last, progress)
    points, events = [], []

    def record(sol, event, m):
        pt = _branch_point(target, sol, event, m)
        points.append(pt)
        if event:
            events.append({"param": pt["param"], "kind": event})
        if progress:
            progress(f"point {len(points)}: {target.name} = {pt['param']:.6g}, speed "
                     f"{pt['speed']:.4f} m/s, max |multiplier| {pt['max_modulus']:.3f}"
                     + (f"  <- {event}" if event else ""))
        return m

    m_prev = record(sol, None, map_multipliers(sol.jac[:, :-1]))
    t = _null(sol.jac)
    end = "the most points (max_points) before the target"
    while len(points) < max_points:
        new, failed = _predict_correct(correct, sol.z, t, ds, e_w)
        if new is None:
            ds *= 0.5
            if ds < ds_min:
                end = f"the corrector failed {failed}"
                break
            continue
        t_new = _null(new.jac, t)
        m = map_multipliers(new.jac[:, :-1])
        m_prev = record(new, _event(t, t_new, new.z[-1], m, m_prev), m)
        sol, t = new, t_new
        stop = _branch_end(target, new.z[-1], t)
        if stop:
            end = stop
            break
        if new.iterations <= 2:
            ds = min(1.5 * ds, ds_max)
    reached = end == _REACHED
    return ArclengthBranch(walker=cfg.walker.name, method="arclength",
                           param=target.name, start=target.start, to=target.to,
                           points=points, reached=reached, end=end, events=events,
                           tol=last["tol"], per=cfg.options.per)


def _predict_correct(correct, z, t, ds: float, e_w):
    """One predictor-corrector step from `z` along the tangent `t`, landed on w = 1
    exactly where it passes the target: (the Correction, None), or (None, where the
    corrector failed). A prediction past the target is cut back along the tangent
    to w = 1 and corrected there (no corrector solve past the target); a
    corrected point past it, to the secant's crossing of w = 1."""
    zp = z + ds * t
    w0 = z[-1]
    if zp[-1] < 1.0:
        new = correct(zp, t)
        if new is None:
            return None, "at the smallest step"
        if new.z[-1] < 1.0:
            return new, None
        zp = new.z  # the corrector crossed the target: land on the secant
    zl = z + (1.0 - w0) / (zp[-1] - w0) * (zp - z)
    zl[-1] = 1.0
    final = correct(zl, e_w)
    return final, (None if final is not None else "at the target")


_REACHED = "reached the target"


def _branch_end(target, w: float, t) -> str | None:
    """Why the branch ends at the point of scaled parameter `w` and tangent `t`, or
    None where it goes on."""
    if w >= 1.0:
        return _REACHED
    if w < 0.0 and t[-1] < 0:
        return "the branch turned back past its start"
    if not _valid(target, target.start + (target.to - target.start) * w):
        return "the branch left the parameter's physical range"
    return None


def branch_table(result) -> list[list]:
    """Rows of the CSV: the columns of `COLUMNS` (the study's scheme has no
    multipliers: empty cells)."""
    rows = []
    for p in result["points"]:
        rows.append([p["param"], p.get("speed"), p.get("step_length"),
                     p.get("step_period"), p.get("max_modulus"),
                     p.get("stable", p.get("outcome") == "periodic"), p.get("event")])
    return rows
