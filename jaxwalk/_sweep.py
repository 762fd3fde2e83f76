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
periodic gait gets the report of one step ([`jaxwalk._report.step_report`][]:
speed, step, mCOT from the energy accounting, Froude number, double support).
For powered walkers the fit of step length against speed, l ~ v^a, is reported
(the study compares gaits whose step length scales as v^0.42).
"""

from __future__ import annotations

import copy
import time

import jax
import jax.numpy as jnp
import numpy as np

from ._config import (
    CONTACT_PARAMS,
    GROUND_PARAMS,
    ConfigError,
    apply_overrides,
    config_from_dict,
)
from ._continuation import _left_footfall
from ._report import step_report
from ._rollout import simulate
from ._strategies import OUTCOME_NAMES, PERIODIC

COLUMNS = ("value", "outcome", "steps", "speed", "step_length", "step_period", "mcot",
           "mcot_expected", "froude", "double_support")


def sweep_points(cfg):
    """(section.key, values, start) of the config's `[sweep]`, checked: every value
    must make a valid config (a ConfigError naming it if not)."""
    sw = cfg.extra.get("sweep", {})
    name, values, start = sw["param"], sw["values"], sw["start"]
    if not name:
        raise ConfigError("sweep.param: missing; the parameter to sweep (key or "
                          "section.key)")
    sections = {"params": cfg.walker.params, "contact": CONTACT_PARAMS,
                "ground": GROUND_PARAMS}
    sec, _, key = str(name).rpartition(".")
    found = [s for s, spec in sections.items() if key in spec and sec in ("", s)]
    if not found:
        raise ConfigError(f"sweep.param = {name!r}: the {cfg.walker.name} walker has no "
                          "such parameter")
    full = f"{found[0]}.{key}"
    if not values:
        raise ConfigError("sweep.values: empty; give the values to sweep")
    if sections[found[0]][key].kind is int:  # the list arrives as floats
        if not all(float(v).is_integer() for v in values):
            raise ConfigError(f"sweep.values = {values}: {full} takes integers")
        values = [int(v) for v in values]
    from . import _distributed

    if _distributed.process_count() > 1 and start != "config":
        raise ConfigError(f"sweep.start = {start!r} chains each value to the gaits solved "
                          "before it, so its values cannot be split over processes; use "
                          "sweep.start = \"config\" for a multi-process sweep")
    cfgs = [point_config(cfg, full, v) for v in values]
    return full, list(values), start, cfgs


def point_config(cfg, name: str, value):
    """The config with `name = value`, validated (a ConfigError naming the sweep)."""
    doc = apply_overrides(copy.deepcopy(cfg.raw), [f"{name}={value!r}"])
    try:
        return config_from_dict(doc, path=cfg.path)
    except ConfigError as e:
        raise ConfigError(f"sweep.values: {e}") from None


def sweep(cfg, *, progress=None, run=None, resume=False) -> dict:
    """Run the config's `[sweep]` (module doc). Returns a dict: `param`, `start`,
    `points` (one dict per value: `value`, `outcome`, `steps`, and for a gait
    `speed`, `step_length`, `step_period`, `mcot`, `mcot_expected`, `froude`,
    `double_support`, plus the walker's headline parameters), `length_exponent`
    (the fitted a of l ~ v^a over the gaits, None with fewer than 3) and `wall_s`.

    With `run` (a [`jaxwalk._runs.RunFolder`][]) every finished value is
    checkpointed; with `resume` the values finished before are taken from there.
    In a multi-process run the values are dealt out over the processes (only with
    `start = "config"`: the other starts chain each value to those before it)."""
    from . import _distributed

    name, values, start, cfgs = sweep_points(cfg)
    me, procs = _distributed.process_index(), _distributed.process_count()
    mine = _distributed.deal(len(values), [1] * procs)[me]
    t0 = time.perf_counter()
    done = _restore(run, len(values), progress) if (run is not None and resume) else {}
    y_prev, solved = None, []
    for k in mine:
        v, c = values[k], cfgs[k]
        if k in done:  # finished before the run was stopped
            pt, y = done[k]
            y_prev = y
            if y is not None:
                solved.append((v, y))
            continue
        pt, y = _point(cfg, c, v, start, y_prev, solved)
        y_prev = y
        if y is not None:
            solved.append((v, y))
        done[k] = (pt, y)
        if run is not None:
            run.save_record(me, {"processes": procs, "points": {
                str(i): {"point": p, "y": None if yy is None else [float(a) for a in yy]}
                for i, (p, yy) in done.items() if i in set(mine.tolist())}})
        if progress:
            ok = pt["outcome"] == "periodic"
            progress(f"{k + 1}/{len(values)}: {name} = {v}: {pt['outcome']} after "
                     f"{pt['steps']} steps" + (f", speed {pt['speed']:.4f} m/s, "
                                               f"mCOT {pt['mcot']:.4f}" if ok else ""))
    if procs > 1:
        shares = _distributed.exchange({str(k): done[k][0] for k in mine})
        points = [None] * len(values)
        for share in shares:
            for k, pt in share.items():
                points[int(k)] = pt
    else:
        points = [done[k][0] for k in range(len(values))]
    gaits = [p for p in points if p["outcome"] == "periodic"]
    exponent = None
    if len(gaits) >= 3:
        v = np.log([p["speed"] for p in gaits])
        if np.ptp(v) > 0:
            exponent = float(np.polyfit(v, np.log([p["step_length"] for p in gaits]), 1)[0])
    return {"walker": cfg.walker.name, "param": name, "start": start, "points": points,
            "length_exponent": exponent, "wall_s": time.perf_counter() - t0}


def _point(cfg, c, v, start, y_prev, solved):
    """The sweep's point at value `v` (config `c`): (point dict, left-footfall
    state of its gait or None)."""
    model = c.model()
    # every start is a left footfall (the start of DSLF)
    y0 = c.initial_state()
    if start == "previous" and y_prev is not None:
        y0 = jnp.asarray(y_prev)
    elif start == "nearest" and solved:
        y0 = jnp.asarray(min(solved, key=lambda s: abs(s[0] - v))[1])
    walk = jax.device_get(simulate(model, y0, c.options))
    pt = {"value": v, "outcome": OUTCOME_NAMES[int(walk.outcome)],
          "steps": int(walk.n_steps),
          **{h: float(c.params[h]) for h in cfg.walker.headline}}
    if int(walk.outcome) != PERIODIC:
        return pt, None
    y = _left_footfall(model, walk)
    rep = step_report(c, y, 0, period_hint=float(walk.gait_period))
    pt.update({key: rep[key] for key in COLUMNS[3:]})
    return pt, y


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


def save_sweep(result: dict, stem: str) -> list[str]:
    """Write a sweep as `stem.csv` (one row per value), `stem.json` and `stem.png`
    (speed and step period against the value, mCOT against Froude number)."""
    from . import _io, plots

    extra = [k for k in result["points"][0] if k not in COLUMNS]
    _io.write_csv(stem + ".csv", [result["param"], *COLUMNS[1:], *extra],
                  [[p.get(k) for k in (*COLUMNS, *extra)] for p in result["points"]])
    _io.write_json(stem + ".json", result)
    plots.sweep(result, stem + ".png")
    return [stem + ".csv", stem + ".json", stem + ".png"]
