r"""The config's schema: every section's keys as `Param` specs (defaults, units,
checks), the study sections, the names renamed, and the reading of one value or
section against its spec (a ConfigError in one line at the first thing wrong).
"""

from __future__ import annotations

import math

from .._io import short
from .._sim._options import PERIODICITY_PER, START_FROM
from ..walkers._base import (
    Param,
    nonnegative,
    positive,
)


class ConfigError(ValueError):
    """A config problem, worded for the user (one line)."""


_SOLVERS = ("dopri5", "tsit5", "bosh3")

OPTION_KEYS = {
    "integrate": {
        "solver": Param("dopri5", "-", "diffrax explicit Runge-Kutta solver",
                        check=lambda v: v in _SOLVERS, allowed=" | ".join(_SOLVERS),
                        kind=str),
        "rtol": Param(1e-5, "-", "relative error tolerance", **positive()),
        "atol": Param(1e-5, "-", "absolute error tolerance", **positive()),
        "dt_max": Param(1e-4, "s", "largest integration step", **positive()),
        "dt0": Param(1e-5, "s", "first integration step", **positive()),
        "dt_min": Param(1e-10, "s", "a step below this means the rollout diverged",
                        **positive()),
        "t_max": Param(20.0, "s", "simulated time budget", **positive()),
    },
    "events": {
        "force_threshold": Param(1e-6, "N", "a foot is loaded above this normal force",
                                 **nonnegative()),
        "off_height": Param(0.0, "m", "a loaded foot's foot-off also needs it this far "
                            "above the ground, so that a heel rebound or a chattering "
                            "contact (force zero for an instant) fires none (0: the force "
                            "alone)", **nonnegative()),
        "phase_timeout": Param(2.0, "s", "a phase longer than this ends as timeout",
                               **positive()),
        "min_hip_height": Param(0.5, "leg lengths", "fall below this hip height",
                                check=lambda v: 0 <= v < 1, allowed="in [0, 1)"),
        "max_rate": Param(1e3, "m/s, rad/s", "diverged above this generalised speed",
                          **positive()),
        "max_steps": Param(64, "-", "steps recorded (the rollout ends when full)",
                           check=lambda v: 1 <= v <= 100_000, allowed="1..100000",
                           kind=int),
        "locate": Param(True, "-", "switch at the time a condition changes, located "
                        "inside the integration step (smooth step maps); false: at the "
                        "end of the step (the study's scheme)", kind=bool),
        "start": Param("footfall", "-", "the initial state is a footfall (both contacts "
                       "on, both knees locked) or any state, its phase and switches read "
                       "from it (a foot bearing no load starts clear, its knee free)",
                       check=lambda v: v in START_FROM, allowed=" | ".join(START_FROM),
                       kind=str),
    },
    "periodicity": {
        "n_check": Param(5, "-", "N_c: steps in the periodicity test",
                         check=lambda v: v >= 2, allowed=">= 2", kind=int),
        "eps": Param(5e-5, "m/s", "eps_c: std of the average speeds below this",
                     **positive()),
        "stop_when_periodic": Param(True, "-", "end the rollout once periodic",
                                    kind=bool),
        "per": Param("footfall", "-", "a step of the test and of the gait's statistics: "
                     "one footfall, or a gait cycle of two (period-two gaits)",
                     check=lambda v: v in PERIODICITY_PER,
                     allowed=" | ".join(PERIODICITY_PER), kind=str),
    },
    "output": {
        "n_save": Param(0, "-", "trajectory samples to keep (0 = none)",
                        check=lambda v: 0 <= v <= 1_000_000, allowed="0..1000000",
                        kind=int),
        "save_dt": Param(0.01, "s", "time between trajectory samples (>= dt_max)",
                         **positive()),
    },
}

MODEL_SECTIONS = ("params", "contact", "ground", "initial")

CELLMAP_KEYS = {
    "chunk_steps": Param(2500, "-", "integration steps of each cell between two "
                         "retirements of finished cells (the first two chunks: a quarter "
                         "and a half of it)", check=lambda v: v >= 8, allowed=">= 8",
                         kind=int),
    "block": Param(256, "-", "cells per program call", check=lambda v: v >= 1,
                   allowed=">= 1", kind=int),
    "gait_tol": Param(1e-3, "-", "relative tolerance for two cells to share a gait",
                      **positive()),
    "decide": Param("early", "-", "when a walking cell is periodic: early (its footfalls "
                    "contract onto a gait another cell has passed the study's test in) or "
                    "study (the study's test only)", check=lambda v: v in ("early", "study"),
                    allowed="early | study", kind=str),
    "early_radius": Param(0.1, "rad, rad/s, m", "early: largest distance (any component "
                          "of the footfall state) from the gait's footfall state",
                          **positive()),
    "early_steps": Param(3, "-", "early: consecutive footfalls each closer to the gait "
                         "by 10 % or more", check=lambda v: 1 <= v <= 32, allowed="1..32",
                         kind=int),
    "max_cells": Param(1_000_000, "-", "most cells a grid may have (the study's largest "
                       "map has 2560); a larger grid is refused before any work, and one "
                       "whose cells would not fit in the free memory too",
                       check=lambda v: v >= 1, allowed=">= 1", kind=int),
}

# Keys that earlier versions read, and what took their place
RENAMED = {
    "cellmap.chunk_time": "replaced by cellmap.chunk_steps, the integration steps of "
                          "each cell between two retirements",
}

OPTIMIZE_KEYS = {
    "variables": Param({}, "-", "design variables: a table of { lo, hi } bounds by "
                       "parameter name (key or section.key), started at the config's "
                       "values", check=lambda v: isinstance(v, dict),
                       allowed="a table of { lo, hi }", kind=dict),
    "step_length": Param(1.25, "m", "target step length", **positive()),
    "step_period": Param(1.0, "s", "target step period", **positive()),
    "stride": Param(False, "-", "the targets are a stride's (two steps, a left footfall "
                    "to the next), as the study's 1.25 m in 1 s", kind=bool),
    "slope_weight": Param(1e-4, "1/deg", "weight of the slope (deg) in the objective",
                          check=lambda v: v >= 0, allowed=">= 0"),
    "penalty": Param(100.0, "-", "objective where no periodic gait is found",
                     **positive()),
    "max_evals": Param(200, "-", "Nelder-Mead: most objective evaluations",
                       check=lambda v: v >= 1, allowed=">= 1", kind=int),
    "iterations": Param(20, "-", "gradient method: most iterations",
                        check=lambda v: v >= 1, allowed=">= 1", kind=int),
}

SWEEP_KEYS = {
    "param": Param("", "-", "the parameter to sweep (key or section.key)", kind=str),
    "values": Param([], "-", "its values, in order", kind=list),
    "start": Param("nearest", "-", "each value's rollout starts from the gait of the "
                   "nearest value solved so far (nearest), of the previous value "
                   "(previous), or from the config's initial state (config)",
                   check=lambda v: v in ("nearest", "previous", "config"),
                   allowed="nearest | previous | config", kind=str),
    "follow": Param({}, "-", "parameters that follow the swept value at a fixed offset, "
                    "e.g. { mu_d = -0.1 } for mu_d = mu_s - 0.1",
                    check=lambda v: isinstance(v, dict) and all(
                        isinstance(x, int | float) and not isinstance(x, bool)
                        for x in v.values()),
                    allowed="a table of numbers by parameter name", kind=dict),
    "redesign": Param(False, "-", "at each value, re-optimise the [optimize] variables "
                      "(gradient method, from the start's design) and report the "
                      "optimum's largest step-up and step-down", kind=bool),
}

# The step map's integration for Newton's method (refine, continuation, the
# gradient design, the sweeps): a tolerance of its own, far below the cell map's,
# so that the map is smooth to well below the fixed point's tolerance. Traced: a
# new tolerance compiles nothing.
REFINE_KEYS = {
    "solver": Param("dopri5", "-", "diffrax solver of the step map's integration (a "
                    "fifth-order pair takes fewer steps, and so makes fewer step-size "
                    "decisions, at a tight tolerance than the cell map's third-order "
                    "one)", check=lambda v: v in _SOLVERS, allowed=" | ".join(_SOLVERS),
                    kind=str),
    "rtol": Param(1e-10, "-", "relative error tolerance of the step map's integration",
                  **positive()),
    "atol": Param(1e-10, "-", "absolute error tolerance of the step map's integration",
                  **positive()),
    "tol": Param(1e-10, "-", "Newton converged: |P(u) - u| below this",
                 **positive()),
}

# Sections of the studies, read by their commands: [grid] is checked against the
# walker by `jaxwalk cellmap` (its keys are the walker's initial variables).
STUDY_SECTIONS = {"grid": None, "cellmap": CELLMAP_KEYS, "optimize": OPTIMIZE_KEYS,
                  "sweep": SWEEP_KEYS, "refine": REFINE_KEYS}


def _fmt(v):
    return short(repr(v) if isinstance(v, str) else str(v))


def _coerce(where: str, value, spec: Param):
    kind = spec.kind
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} = {_fmt(value)}: must be a number")
        value = float(value)
        if not math.isfinite(value) and where.split(".")[-1] not in ("step_x0", "step_x1"):
            raise ConfigError(f"{where} = {_fmt(value)}: must be finite")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {_fmt(value)}: must be an integer")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {_fmt(value)}: must be true or false")
    elif kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {_fmt(value)}: must be a string")
    elif kind is list:
        if not isinstance(value, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in value
        ):
            raise ConfigError(f"{where} = {_fmt(value)}: must be a list of numbers")
        value = [float(x) for x in value]
    if spec.check is not None and not spec.check(value):
        raise ConfigError(f"{where} = {_fmt(value)}: must be {spec.allowed}")
    return value


def _section(doc: dict, name: str, spec: dict, *, required_ok=False) -> dict:
    given = doc.get(name, {})
    if not isinstance(given, dict):
        raise ConfigError(f"[{name}] must be a table of keys")
    for key in given:
        if key not in spec:
            allowed = ", ".join(sorted(spec)) or "(none)"
            was = RENAMED.get(f"{name}.{key}")
            hint = f" ({was})" if was else ""
            raise ConfigError(f"{name}.{short(key)}: unknown key{hint}; allowed: {allowed}")
    out = {}
    for key, p in spec.items():
        if key in given:
            out[key] = _coerce(f"{name}.{key}", given[key], p)
        elif p.default is None and not required_ok and p.kind is not list:
            raise ConfigError(f"{name}.{key}: missing required value ({p.doc}, {p.unit})")
        else:
            out[key] = p.default
    return out


# [section] key -> RolloutOptions field, where the names differ or the section is
# not [integrate] (whose keys are the fields' own names)
OPTION_FIELDS = {
    ("events", "force_threshold"): "force_threshold",
    ("events", "off_height"): "off_height",
    ("events", "phase_timeout"): "phase_timeout",
    ("events", "min_hip_height"): "min_hip_height",
    ("events", "max_rate"): "max_rate",
    ("events", "max_steps"): "max_steps",
    ("events", "locate"): "locate_events",
    ("events", "start"): "start",
    ("periodicity", "n_check"): "n_check",
    ("periodicity", "eps"): "eps_check",
    ("periodicity", "stop_when_periodic"): "stop_when_periodic",
    ("periodicity", "per"): "per",
    ("output", "n_save"): "n_save",
    ("output", "save_dt"): "save_dt",
}
