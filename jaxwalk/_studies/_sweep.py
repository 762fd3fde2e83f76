r"""Parameter sweeps: the gait, its cost of transport and Froude number at each of a
list of parameter values (the study's compass cases, mCOT against Froude number).

The config's `[sweep]` section names one parameter (`param`, key or
`section.key`: a model parameter, continuous or an integer such as the compass
walker's Table III `case`) and its `values`, swept in the order given. At each
value the walker is rolled out until periodic, from the gait of the nearest
value solved so far (`start = "nearest"`, the default: the study's nearest known
solution, the config's initial state for the first value), from the previous
value's gait (`start = "previous"`), or from the config's own initial state
(`start = "config"`); a
periodic gait gets the report of one step ([`jaxwalk._studies._report.step_report`][]:
speed, step, mCOT from the energy accounting, Froude number, double support).
For powered walkers the fit of step length against speed, l ~ v^a, is reported
(the study compares gaits whose step length scales as v^0.42).
"""

from __future__ import annotations

import copy
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import _io
from .._config import ConfigError, apply_overrides, config_from_dict, resolve_param
from .._runs import _distributed
from .._sim._rollout import simulate
from .._sim._strategies import OUTCOME_NAMES, PERIODIC
from ._design import design_problem, gradient_design
from ._record import Record
from ._report import step_report
from ._robustness import robustness
from ._section import left_footfall

COLUMNS = ("value", "outcome", "steps", "speed", "step_length", "step_period", "mcot",
           "mcot_expected", "froude", "double_support")


@dataclasses.dataclass(frozen=True, eq=False)
class SweepResult(Record):
    """What [`sweep`][jaxwalk.sweep] found (fields also read as keys, as in the JSON
    file of `jaxwalk sweep`).

    - `walker`; `param`: the swept parameter; `start`: `nearest`, `previous` or
      `config` (module doc).
    - `points`: one dict per value, in the order given: `value`, `outcome`,
      `steps`, and for a gait `speed`, `step_length`, `step_period`, `mcot`,
      `mcot_expected`, `froude`, `double_support`, plus the walker's headline
      parameters. A redesign sweep's points have the `DESIGN_COLUMNS` instead
      (the optimum's objective, gait, step-height limits on a stone, stability,
      evaluations, and its design variables).
    - `length_exponent`: the fitted a of l ~ v^a over the gaits (None with fewer
      than 3, or speeds within 1 % of each other).
    - `redesign`: whether each value was re-optimised; `columns`: the table's
      columns; `block`: the step-height columns' block (`stone`) or None.
    - `wall_s`: this process's time (s).
    """

    walker: str
    param: str
    start: str
    points: list
    length_exponent: float | None
    redesign: bool
    columns: list
    block: str | None
    wall_s: float

    def save(self, stem: str) -> list[str]:
        """Write `stem.csv` (one row per value) and `stem.json`, each whole or not at
        all; returns the paths (the picture is `jaxwalk.plots.sweep`'s)."""
        columns = list(self.columns or COLUMNS)
        extra = []
        for p in self.points:
            extra += [k for k in p if k not in columns and k not in extra]
        return _io.write_table_and_json(
            stem, [self.param, *columns[1:], *extra],
            [[p.get(k) for k in (*columns, *extra)] for p in self.points], self)


def sweep_points(cfg):
    """(section.key, values, start, configs) of the config's `[sweep]`, checked:
    every value must make a valid config (a ConfigError naming it if not)."""
    sw = cfg.extra.get("sweep", {})
    name, values, start = sw["param"], sw["values"], sw["start"]
    if not name:
        raise ConfigError("sweep.param: missing; the parameter to sweep (key or "
                          "section.key)")
    sec, key, spec = resolve_param(cfg, str(name), "sweep.param =", continuous=False)
    full = f"{sec}.{key}"
    if not values:
        raise ConfigError("sweep.values: empty; give the values to sweep")
    if spec.kind is int:  # the list arrives as floats
        if not all(float(v).is_integer() for v in values):
            raise ConfigError(f"sweep.values = {values}: {full} takes integers")
        values = [int(v) for v in values]
    follow = {}
    for other, offset in (sw.get("follow") or {}).items():
        s2, k2, spec2 = resolve_param(cfg, str(other), "sweep.follow:")
        if f"{s2}.{k2}" == full:
            raise ConfigError(f"sweep.follow: {full} is the swept parameter itself")
        follow[f"{s2}.{k2}"] = float(offset)
    if sw.get("redesign"):
        prob = design_problem(cfg)  # the [optimize] section, checked
        if full in prob.names:
            raise ConfigError(f"sweep.param = {full}: also an optimize variable; sweep "
                              "a parameter the design does not set")

    if _distributed.process_count() > 1 and start != "config":
        raise ConfigError(f"sweep.start = {start!r} chains each value to the gaits solved "
                          "before it, so its values cannot be split over processes; use "
                          "sweep.start = \"config\" for a multi-process sweep")
    cfgs = [point_config(cfg, {full: v, **{k: v + d for k, d in follow.items()}})
            for v in values]
    return full, list(values), start, cfgs


def point_config(cfg, values: dict):
    """The config with `values` ({section.key: value}) in place, validated (a
    ConfigError naming the sweep)."""
    doc = apply_overrides(copy.deepcopy(cfg.raw), [f"{k}={v!r}" for k, v in values.items()])
    try:
        return config_from_dict(doc, path=cfg.path)
    except ConfigError as e:
        raise ConfigError(f"sweep.values: {e}") from None


def length_exponent(gaits) -> float | None:
    """a of the fit step length ~ speed^a over the gaits (dicts with `speed` and
    `step_length`); None with fewer than 3 or speeds within 1 % of each other (a
    redesign sweep holds the speed: a fit there says nothing)."""
    if len(gaits) < 3:
        return None
    v = np.log([p["speed"] for p in gaits])
    if np.ptp(v) <= 0.01:
        return None
    return float(np.polyfit(v, np.log([p["step_length"] for p in gaits]), 1)[0])


def sweep(cfg, *, progress=None, run=None, resume=False) -> SweepResult:
    """Run the config's `[sweep]` (module doc); returns a
    [`SweepResult`][jaxwalk.SweepResult].

    With `run` (a [`jaxwalk._runs._folder.RunFolder`][]) every finished value is
    checkpointed; with `resume` the values finished before are taken from there.
    In a multi-process run the values are dealt out over the processes (only with
    `start = "config"`: the other starts chain each value to those before it)."""
    name, values, start, cfgs = sweep_points(cfg)
    sw_redesign = bool(cfg.extra.get("sweep", {}).get("redesign"))
    if sw_redesign:
        design_names = list(design_problem(cfg).names)
    me, procs = _distributed.process_index(), _distributed.process_count()
    mine = _distributed.deal(len(values), [1] * procs)[me]
    t0 = time.perf_counter()
    done = _restore(run, len(values), progress) if (run is not None and resume) else {}
    y_prev, solved = None, []
    owned = set(mine.tolist())
    for k in mine:
        v, c = values[k], cfgs[k]
        fresh = k not in done  # else finished before the run was stopped
        if fresh:
            origin = _origin(start, v, y_prev, solved)
            if sw_redesign:
                def say(msg, v=v):
                    if progress:
                        progress(f"{name} = {v}: {msg}")
                done[k] = _design_point(cfg, c, v, origin, say)
            else:
                done[k] = _point(cfg, c, v, origin)
        pt, y_prev = done[k]
        if y_prev is not None:
            solved.append((v, y_prev))
        if not fresh:
            continue
        if run is not None:
            run.save_record(me, {"processes": procs, "points": {
                str(i): {"point": p, "y": None if yy is None else [float(a) for a in yy]}
                for i, (p, yy) in done.items() if i in owned}})
        if progress:
            progress(f"{k + 1}/{len(values)}: {name} = {v}: "
                     + _point_message(pt, design_names if sw_redesign else None))
    points = _gather(done, mine, len(values), procs)
    gaits = [p for p in points if p["outcome"] == "periodic"]
    exponent = length_exponent(gaits)
    columns = (DESIGN_COLUMNS[:3] + tuple(design_names) + DESIGN_COLUMNS[3:]
               if sw_redesign else COLUMNS)
    return SweepResult(walker=cfg.walker.name, param=name, start=start, points=points,
                       length_exponent=exponent, redesign=sw_redesign,
                       columns=list(columns), block="stone" if sw_redesign else None,
                       wall_s=time.perf_counter() - t0)


def _point_message(pt: dict, design_names) -> str:
    """One value's line of progress: its outcome and gait, or (a redesign sweep:
    `design_names` given) its optimum's design and step-height limits."""
    ok = pt["outcome"] == "periodic"
    if design_names is None:
        return (f"{pt['outcome']} after {pt['steps']} steps"
                + (f", speed {pt['speed']:.4f} m/s, mCOT {pt['mcot']:.4f}" if ok else ""))
    if not ok:
        return f"no gait ({pt.get('note')})"
    design = ", ".join(f"{n} = {pt[n]:.5g}" for n in design_names)
    limits = (f"step-up {pt['step_up']:+.4f} m, step-down {pt['step_down']:+.4f} m (stone)"
              if pt["step_up"] is not None else pt.get("note", ""))
    return f"{design}; {limits}"


def _gather(done: dict, mine, n: int, procs: int) -> list:
    """Every value's point in order: this process's (`done`, the values `mine`),
    and in a multi-process run the others' too (an exchange across processes)."""
    if procs == 1:
        return [done[k][0] for k in range(n)]
    shares = _distributed.exchange({str(k): done[k][0] for k in mine})
    points = [None] * n
    for share in shares:
        for k, pt in share.items():
            points[int(k)] = pt
    return points


def _origin(start, v, prev, solved):
    """What value `v` starts from: the previous value's result (`previous`), the
    nearest solved value's (`nearest`), or None for the config's own."""
    if start == "previous":
        return prev
    if start == "nearest" and solved:
        return min(solved, key=lambda s: abs(s[0] - v))[1]
    return None


def _point(cfg, c, v, origin):
    """The sweep's point at value `v` (config `c`), rolled out from the state
    `origin` (None: the config's initial state): (point dict, left-footfall state
    of its gait or None)."""
    model = c.model()
    # every start is a left footfall (the start of DSLF)
    y0 = c.initial_state() if origin is None else jnp.asarray(origin)
    walk = jax.device_get(simulate(model, y0, c.options))
    pt = {"value": v, "outcome": OUTCOME_NAMES[int(walk.outcome)],
          "steps": int(walk.n_steps),
          **{h: float(c.params[h]) for h in cfg.walker.headline}}
    if int(walk.outcome) != PERIODIC:
        return pt, None
    y = left_footfall(model, walk)
    rep = step_report(c, y, 0, period_hint=float(walk.gait_period))
    pt.update({key: rep[key] for key in COLUMNS[3:]})
    return pt, y


DESIGN_COLUMNS = ("value", "outcome", "objective", "step_length", "step_period", "speed",
                  "mcot", "froude", "step_up", "step_down", "step_up_fraction",
                  "step_down_fraction", "stable", "evaluations")


def _design_point(cfg, c, v, origin, progress=None):
    """The redesign sweep's point at value `v`: the [optimize] design re-optimised
    by the gradient method from the design `origin` (another value's optimum;
    None: the config's design), its gait's report and step-height limits;
    (point dict, the optimum's design vector or None)."""
    prob = design_problem(c)
    if origin is not None:
        c = point_config(c, dict(zip(prob.names, map(float, origin))))
    pt = {"value": v, "outcome": "no gait", "steps": 0}
    try:
        d = gradient_design(c, design_problem(c), progress=progress)
    except ConfigError as e:  # no gait to start from, or no converged fixed point
        pt["note"] = str(e)
        return pt, None
    best = d["optimum"]
    c_opt = point_config(c, best["x"])
    y = np.asarray(d["section_state"], float)
    rep = step_report(c_opt, y, 0, period_hint=best["step_period"])
    try:
        rob = robustness(c_opt, section=(y, best["step_length"], best["step_period"]),
                         progress=progress, block="stone")
    except ConfigError as e:  # the optimum's gait does not survive even flat ground
        rob = dict.fromkeys(("step_up", "step_down", "step_up_fraction",
                             "step_down_fraction"))
        pt["note"] = str(e)
    pt.update(outcome="periodic", steps=None, objective=best["objective"],
              step_length=best["step_length"], step_period=best["step_period"],
              speed=rep["speed"], mcot=rep["mcot"], froude=rep["froude"],
              step_up=rob["step_up"], step_down=rob["step_down"],
              step_up_fraction=rob["step_up_fraction"],
              step_down_fraction=rob["step_down_fraction"], stable=bool(d["stable"]),
              evaluations=d["evaluations"], **best["x"])
    pt["double_support"] = rep["double_support"]
    return pt, np.array([best["x"][n] for n in prob.names])


def _restore(run, n, progress) -> dict:
    """{value index: (point, state or None)} of the values a stopped sweep finished."""
    done = {}
    for rec in run.load_records():
        for k, item in rec["points"].items():
            y = None if item["y"] is None else np.asarray(item["y"], float)
            if 0 <= int(k) < n:
                done[int(k)] = (item["point"], y)
    if progress:
        progress(f"{run.folder}: resuming with {len(done)} of the {n} values finished")
    return done
