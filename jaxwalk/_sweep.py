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
    cfgs = [point_config(cfg, full, v) for v in values]
    return full, list(values), start, cfgs


def point_config(cfg, name: str, value):
    """The config with `name = value`, validated (a ConfigError naming the sweep)."""
    doc = apply_overrides(copy.deepcopy(cfg.raw), [f"{name}={value!r}"])
    try:
        return config_from_dict(doc, path=cfg.path)
    except ConfigError as e:
        raise ConfigError(f"sweep.values: {e}") from None


def sweep(cfg, *, progress=None) -> dict:
    """Run the config's `[sweep]` (module doc). Returns a dict: `param`, `start`,
    `points` (one dict per value: `value`, `outcome`, `steps`, and for a gait
    `speed`, `step_length`, `step_period`, `mcot`, `mcot_expected`, `froude`,
    `double_support`, plus the walker's headline parameters), `length_exponent`
    (the fitted a of l ~ v^a over the gaits, None with fewer than 3) and `wall_s`."""
    name, values, start, cfgs = sweep_points(cfg)
    t0 = time.perf_counter()
    y_prev, solved, points = None, [], []
    for k, (v, c) in enumerate(zip(values, cfgs)):
        model = c.model()
        # every start is a left footfall (the start of DSLF)
        y0 = c.initial_state()
        if start == "previous" and y_prev is not None:
            y0 = jnp.asarray(y_prev)
        elif start == "nearest" and solved:
            y0 = jnp.asarray(min(solved, key=lambda s: abs(s[0] - v))[1])
        walk = jax.device_get(simulate(model, y0, c.options))
        ok = int(walk.outcome) == PERIODIC
        y_prev = None
        pt = {"value": v, "outcome": OUTCOME_NAMES[int(walk.outcome)],
              "steps": int(walk.n_steps),
              **{h: float(c.params[h]) for h in cfg.walker.headline}}
        if ok:
            y_prev = _left_footfall(model, walk)
            solved.append((v, y_prev))
            rep = step_report(c, y_prev, 0, period_hint=float(walk.gait_period))
            pt.update({key: rep[key] for key in COLUMNS[3:]})
        points.append(pt)
        if progress:
            progress(f"{k + 1}/{len(values)}: {name} = {v}: {pt['outcome']} after "
                     f"{pt['steps']} steps" + (f", speed {pt['speed']:.4f} m/s, "
                                               f"mCOT {pt['mcot']:.4f}" if ok else ""))
    gaits = [p for p in points if p["outcome"] == "periodic"]
    exponent = None
    if len(gaits) >= 3:
        v = np.log([p["speed"] for p in gaits])
        if np.ptp(v) > 0:
            exponent = float(np.polyfit(v, np.log([p["step_length"] for p in gaits]), 1)[0])
    return {"walker": cfg.walker.name, "param": name, "start": start, "points": points,
            "length_exponent": exponent, "wall_s": time.perf_counter() - t0}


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
