"""Configs: TOML files, one per walker and study, validated before anything runs.

A config has these sections (every key is documented in `configs/README.md` and
by `jaxwalk keys WALKER`):

- `[walker]`: `type`: a shipped walker's name (see `jaxwalk.WALKERS`), a walker
  of the user's own (`"path/to/file.py:NAME"`, `"package.module:NAME"` or an
  entry point of the group `jaxwalk.walkers`; see `jaxwalk.load_walker`), and,
  in records, `sha256` of the file that defines such a walker.
- `[params]`: the walker's model parameters.
- `[contact]`: the contact law (Hunt-Crossley stiffness and damping, friction).
- `[ground]`: slope, gravity and the optional step block.
- `[initial]`: the walker's (reduced) initial state.
- `[strategies]`: which event strategies the walker runs (those it has).
- `[integrate]`, `[events]`, `[periodicity]`, `[output]`: options of the rollout.
- further sections of the studies (for example `[grid]`) where a command reads them.

Every problem is reported as a [`ConfigError`][] whose message names the key, the
value and what is allowed, in one line.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.resources
import math
import os
import stat
import tomllib
from typing import Any

import numpy as np

from ._io import free_memory, short
from ._sim._options import PERIODICITY_PER, RolloutOptions
from .walkers import WALKERS
from .walkers._base import (
    CONTACT_PARAMS,
    GROUND_PARAMS,
    STRATEGY_KEYS,
    STRATEGY_NEEDS,
    Param,
    common_checks,
    nonnegative,
    positive,
    strategy_choice,
)
from .walkers._load import WalkerError, check_model, find_walker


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


@dataclasses.dataclass(frozen=True)
class Config:
    """A validated config.

    - `walker`: the [`Walker`][jaxwalk.Walker] kind.
    - `params`: flat dict of model parameters (`[params]`, `[contact]`, `[ground]`).
    - `initial`: the `[initial]` values.
    - `strategies`: the `[strategies]` choices (the walker's defaults filled in).
    - `options`: [`RolloutOptions`][jaxwalk.RolloutOptions].
    - `raw`: the merged TOML document (defaults filled in), for records.
    - `extra`: the sections the rollout does not read (for study commands).
    - `path`: the file it came from.
    """

    walker: Any
    params: dict
    initial: dict
    options: RolloutOptions
    raw: dict
    extra: dict
    path: str
    strategies: dict = dataclasses.field(default_factory=dict)

    def model(self):
        return self.walker.build(self.params, self.strategies)

    def initial_state(self):
        return self.walker.state(self.params, self.initial)

    def with_values(self, values: dict) -> Config:
        """The config with model parameters replaced: `values` maps a parameter's
        `key` or `section.key` (`"slope_deg"`, `"contact.k_c"`) to a number. Every
        check of the loader applies (ranges, cross checks); a
        [`ConfigError`][jaxwalk.ConfigError] says what is wrong."""
        if not isinstance(values, dict):
            raise TypeError(f"with_values: {short(values)}: must be a dict of parameter "
                            "name -> value")
        full = {}
        for name, v in values.items():
            sec, key, spec = resolve_param(self, name, "with_values:", continuous=False)
            if hasattr(v, "item") and np.ndim(v) == 0:
                v = v.item()  # a numpy or JAX scalar
            full[f"{sec}.{key}"] = _coerce(f"with_values: {sec}.{key}", v, spec)
        doc = apply_overrides(copy.deepcopy(self.raw),
                              [f"{k}={v!r}" for k, v in full.items()])
        return config_from_dict(doc, path=self.path)

    def batched_model(self, values: dict):
        """The model with some parameters given per batch element, for
        `batched_rollout(..., model_batched=True)`: `values` maps parameter names
        (as [`with_values`][]) to 1-D arrays of one length n, every other parameter
        is the config's. The arrays' smallest and largest values are checked as
        `with_values` checks a number (each parameter's allowed range is an
        interval). Returns a model whose leaves have a leading axis of length n."""
        import jax
        import jax.numpy as jnp
        import numpy as np

        cols, n = {}, None
        for name, v in values.items():
            a = np.asarray(v, dtype=float)
            if a.ndim != 1 or a.size == 0 or (n is not None and a.size != n):
                raise ConfigError(f"batched_model: {name}: wants a 1-D array of one "
                                  f"length for every parameter (got shape {a.shape}"
                                  + (f", others {n}" if n is not None else "") + ")")
            n = a.size
            sec, key, _ = resolve_param(self, name, "batched_model:")
            for end in (a.min(), a.max()):
                self.with_values({f"{sec}.{key}": float(end)})
            cols[key] = jnp.asarray(a)
        if n is None:
            raise ConfigError("batched_model: no parameter given")
        fixed = {k: v for k, v in self.params.items() if k not in cols}
        return jax.vmap(lambda c: self.walker.build({**fixed, **c}, self.strategies))(cols)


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


def parse_override(item: str) -> tuple[list[str], Any]:
    """`section.key=value` -> (["section", "key"], value); value read as TOML, else
    taken as a string."""
    if "=" not in item:
        raise ConfigError(f"--set {short(item)!r}: expected section.key=value")
    path, text = item.split("=", 1)
    keys = path.strip().split(".")
    if len(keys) < 2 or not all(keys):
        raise ConfigError(f"--set {short(item)!r}: the key must be section.key")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    except RecursionError:
        raise ConfigError(f"--set {short(item)!r}: nested too deeply") from None
    except ValueError as e:  # valid TOML that Python will not read (a 5000-digit integer)
        raise ConfigError(f"--set {short(item)!r}: {short(str(e), 120)}") from None
    return keys, value


def apply_overrides(doc: dict, overrides) -> dict:
    """`doc` with `overrides` (`section.key=value` strings) laid over it (a copy);
    a TypeError when `overrides` is not a list of strings."""
    if isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides or ()):
        raise TypeError(f"overrides = {short(overrides)}: must be a list of "
                        "'section.key=value' strings")
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in doc.items()}
    for item in overrides or ():
        keys, value = parse_override(item)
        node = doc
        for k in keys[:-1]:
            nxt = node.get(k)
            if nxt is None:
                nxt = node[k] = {}
            elif not isinstance(nxt, dict):
                raise ConfigError(f"--set {short(item)!r}: {short(k)} is not a section")
            else:
                nxt = node[k] = dict(nxt)
            node = nxt
        node[keys[-1]] = value
    return doc


def resolve_path(path: str) -> str:
    """A config path, or the name of a bundled config (`compass`, `flatfoot`, ...)."""
    if os.path.exists(path):
        return path
    if os.path.islink(path):  # a link that leads nowhere, or in a loop
        try:
            os.stat(path)
        except OSError as e:
            raise ConfigError(f"config {short(path)!r}: a symbolic link that cannot be "
                              f"followed ({e.strerror})") from None
    name = path if path.endswith(".toml") else path + ".toml"
    try:
        bundled = importlib.resources.files("jaxwalk.configs") / os.path.basename(name)
        if bundled.is_file():
            return str(bundled)
    except ModuleNotFoundError:
        # the source tree itself (`python -m jaxwalk` from the repository's root
        # imports it ahead of the installed package): configs/ beside jaxwalk/
        tree = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                            "configs", os.path.basename(name))
        if os.path.isfile(tree):
            return tree
    raise ConfigError(f"config {short(path)!r}: no such file (nor a bundled config of "
                      "that name); "
                      f"bundled: {', '.join(bundled_configs())}")


def bundled_configs() -> list[str]:
    """The names of the bundled configs (`compass`, `flatfoot`, ...)."""
    try:
        files = [f.name for f in importlib.resources.files("jaxwalk.configs").iterdir()]
    except ModuleNotFoundError:  # the source tree: configs/ beside jaxwalk/
        tree = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                            "configs")
        files = os.listdir(tree) if os.path.isdir(tree) else []
    return sorted(f.removesuffix(".toml") for f in files if f.endswith(".toml"))


MAX_CONFIG_BYTES = 4 << 20  # a config is a page of settings; this is far past any


def read_toml(path: str, _seen=()) -> dict:
    """A config document. A top-level `base = "OTHER.toml"` (a path relative to
    this file, or a bundled config's name) reads OTHER first and lays this file's
    keys over it, section by section: a study config names its walker's config
    and gives only what it changes."""
    path = resolve_path(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise ConfigError(f"config {path!r}: cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"config {path!r}: " + ("a folder" if stat.S_ISDIR(st.st_mode)
                          else "not a regular file (a device, FIFO or socket)")
                          + "; a config is a TOML text file")
    if st.st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"config {path!r}: {st.st_size} bytes, more than a config's "
                          f"{MAX_CONFIG_BYTES} (a TOML text file of settings)")
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config {path!r}: not valid TOML ({e})") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"config {path!r}: not UTF-8 text (byte {e.start}); a config is "
                          "a TOML text file") from None
    except OSError as e:
        raise ConfigError(f"config {path!r}: cannot be read ({e.strerror})") from None
    except ValueError as e:  # valid TOML that Python will not read (a 5000-digit integer)
        raise ConfigError(f"config {path!r}: {short(str(e), 120)}") from None
    except RecursionError:
        raise ConfigError(f"config {path!r}: nested too deeply (a config is a few "
                          "tables of settings)") from None
    if "base" not in doc:
        return doc
    base = doc.pop("base")
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: base = {base!r}: must be the name or path of a config")
    near = os.path.join(os.path.dirname(os.path.abspath(path)), base)
    base_path = near if os.path.exists(near) else base
    if os.path.abspath(resolve_path(base_path)) in _seen or len(_seen) > 8:
        raise ConfigError(f"{path}: base = {base!r}: the configs name each other in a loop")
    merged = read_toml(base_path, (*_seen, os.path.abspath(path)))
    for sec, value in doc.items():
        if isinstance(value, dict) and isinstance(merged.get(sec), dict):
            merged[sec] = {**merged[sec], **value}
        else:
            merged[sec] = value
    return merged


def load_config(path: str, overrides=(), *, extra_sections: dict | None = None) -> Config:
    """Read, override (`section.key=value` strings) and validate a config.

    `extra_sections` maps the names of further sections a command reads to their
    key specs (or to None to accept them unchecked). A TypeError when `path` is
    not a path or `overrides` not a list of strings."""
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"load_config: path = {short(path)}: must be a path (str) or a "
                        "bundled config's name")
    path = os.fspath(path)
    doc = apply_overrides(read_toml(path), overrides)
    return config_from_dict(doc, path=path, extra_sections=extra_sections)


# [section] key -> RolloutOptions field, where the names differ or the section is
# not [integrate] (whose keys are the fields' own names)
OPTION_FIELDS = {
    ("events", "force_threshold"): "force_threshold",
    ("events", "phase_timeout"): "phase_timeout",
    ("events", "min_hip_height"): "min_hip_height",
    ("events", "max_rate"): "max_rate",
    ("events", "max_steps"): "max_steps",
    ("events", "locate"): "locate_events",
    ("periodicity", "n_check"): "n_check",
    ("periodicity", "eps"): "eps_check",
    ("periodicity", "stop_when_periodic"): "stop_when_periodic",
    ("periodicity", "per"): "per",
    ("output", "n_save"): "n_save",
    ("output", "save_dt"): "save_dt",
}


def _base_dir(path) -> str | None:
    """The folder a config's relative walker file is taken from: the config
    file's (None, the working folder, for a config made in Python)."""
    path = os.fspath(path)
    return os.path.dirname(os.path.abspath(path)) if os.path.isfile(path) else None


def _walker_of(doc: dict, path):
    """The [`Found`][jaxwalk.walkers._load.Found] walker of `[walker]`."""
    wsec = doc.get("walker", {})
    if not isinstance(wsec, dict) or "type" not in wsec:
        raise ConfigError(
            f"walker.type: missing required value (one of {', '.join(sorted(WALKERS))}, "
            "or 'FILE.py:NAME' for a walker of your own)"
        )
    for key in wsec:
        if key not in ("type", "sha256"):
            raise ConfigError(f"walker.{short(key)}: unknown key; allowed: type, sha256")
    wtype = wsec["type"]
    if isinstance(wtype, str) and len(wtype) > 4096:
        raise ConfigError(f"walker.type = {_fmt(wtype)}: too long")
    try:
        found = find_walker(wtype, _base_dir(path))
    except WalkerError as e:
        raise ConfigError(str(e)) from None
    if "sha256" in wsec and wsec["sha256"] != found.sha256:
        raise ConfigError(
            f"walker.sha256 = {_fmt(wsec['sha256'])}: {found.file or found.type} is "
            f"another version of the walker now (sha256 {found.sha256}); these "
            "results were made with the version recorded")
    return found


def _initial_of(doc: dict, walker) -> dict:
    initial = _section(doc, "initial", walker.initial)
    if (initial.get("q") is None) != (initial.get("qd") is None):
        raise ConfigError("initial.q and initial.qd: give both or neither")
    if initial.get("q") is not None:
        for key in ("q", "qd"):
            if len(initial[key]) != walker.n_q:
                raise ConfigError(
                    f"initial.{key} = {initial[key]}: must have {walker.n_q} entries"
                )
    return initial


def _strategies_of(doc: dict, walker) -> dict:
    given = doc.get("strategies", {})
    if not isinstance(given, dict):
        raise ConfigError("[strategies] must be a table of keys")
    for key in given:
        if key in STRATEGY_KEYS and key not in walker.strategies:
            has = ", ".join(walker.strategies) or "none"
            raise ConfigError(f"strategies.{key}: the {walker.name} walker has no "
                              f"{STRATEGY_NEEDS[key]}; its strategies: {has}")
    chosen = _section({"strategies": given}, "strategies", STRATEGY_KEYS)
    return strategy_choice(walker.strategies, {k: chosen[k] for k in given})


def _options_of(doc: dict) -> tuple[dict, RolloutOptions]:
    """(the option sections as read, the RolloutOptions they make), cross-checked."""
    opt = {sec: _section(doc, sec, spec) for sec, spec in OPTION_KEYS.items()}
    if opt["output"]["n_save"] > 0 and opt["output"]["save_dt"] < opt["integrate"]["dt_max"]:
        raise ConfigError(
            f"output.save_dt = {opt['output']['save_dt']}: must be >= integrate.dt_max"
            f" = {opt['integrate']['dt_max']}"
        )
    if opt["integrate"]["dt0"] > opt["integrate"]["dt_max"]:
        raise ConfigError(
            f"integrate.dt0 = {opt['integrate']['dt0']}: must be <= integrate.dt_max"
        )
    options = RolloutOptions(**opt["integrate"], **{
        field: opt[sec][key] for (sec, key), field in OPTION_FIELDS.items()})
    if options.n_check + (options.per == "cycle") > options.max_steps:
        need = "n_check + 1 (a cycle is two footfalls)" if options.per == "cycle" else "n_check"
        raise ConfigError(
            f"periodicity.n_check = {options.n_check}: {need} must be <= "
            f"events.max_steps = {options.max_steps}"
        )
    return opt, options


def _users(found, what: str, fn, p):
    """`fn(p)`, a walker's own function; what it raises as one ConfigError line
    when the walker is the user's (a shipped walker's error is a bug: raised)."""
    if found.shipped:
        return fn(p)
    try:
        return fn(p)
    except Exception as e:  # noqa: BLE001 - the user's code, in one line
        raise ConfigError(f"{found.where}: its {what} raised "
                          f"{type(e).__name__}: {short(str(e), 200)}") from None


def config_from_dict(doc: dict, *, path="<dict>", extra_sections=None) -> Config:
    """A validated [`Config`][] from a TOML document (a dict of sections): every
    section and key checked, defaults filled in, a ConfigError (one line) at the
    first thing wrong. `extra_sections` adds study sections ({name: key specs, or
    None for a free table})."""
    extra_sections = {**STUDY_SECTIONS, **(extra_sections or {})}
    known = {"walker", *MODEL_SECTIONS, "strategies", *OPTION_KEYS, *extra_sections}
    for sec in doc:
        if sec not in known:
            raise ConfigError(f"[{short(sec)}]: unknown section; allowed: "
                              f"{', '.join(sorted(known))}")
    found = _walker_of(doc, path)
    walker = found.walker
    params = {}
    params.update(_section(doc, "params", walker.params))
    params.update(_section(doc, "contact", CONTACT_PARAMS))
    params.update(_section(doc, "ground", GROUND_PARAMS))
    initial = _initial_of(doc, walker)
    strategies = _strategies_of(doc, walker)
    params = _users(found, "prepare", walker.prepare, params)
    for key, value, message in (common_checks(params)
                                + _users(found, "cross_checks", walker.cross_checks, params)):
        raise ConfigError(f"{key} = {_fmt(value)}: {message}")
    if not found.shipped:  # a walker of the user's own: checked before any work
        try:
            check_model(found, params, initial, strategies)
        except WalkerError as e:
            raise ConfigError(str(e)) from None
    opt, options = _options_of(doc)
    extra = {sec: doc.get(sec, {}) if spec is None else _section(doc, sec, spec)
             for sec, spec in extra_sections.items()}
    raw = {
        "walker": {"type": found.type,
                   **({"sha256": found.sha256} if found.sha256 else {})},
        "params": {k: params[k] for k in walker.params},
        "contact": {k: params[k] for k in CONTACT_PARAMS},
        "ground": {k: params[k] for k in GROUND_PARAMS},
        "initial": {k: v for k, v in initial.items() if v is not None},
        "strategies": strategies,
        **opt,
        **extra,
    }
    return Config(
        walker=walker, params=params, initial=initial, options=options, raw=raw,
        extra=extra, path=path, strategies=strategies,
    )


def make_config(walker, params: dict | None = None, *, grid: dict | None = None,
                initial: dict | None = None, **sections) -> Config:
    """A validated [`Config`][] from Python values, without a file.

    `walker` is a shipped walker's name, a type as `[walker] type` takes it
    (`"examples/torso.py:TORSO"`, relative to the working folder) or a
    [`Walker`][jaxwalk.Walker] object bound at the top level of a module.

    `params` is one flat dict of model values: each key goes to the section it
    belongs to (`[params]`, `[contact]` or `[ground]`); `grid` maps initial
    variables to `{"lo", "hi", "count"}`; further sections (`integrate`,
    `events`, `periodicity`, `output`, `cellmap`) are passed as keyword dicts.
    Defaults fill what is not given; a walker's required values must be given.

    ```python
    cfg = make_config("compass", {"k_c": 9.392e5, "c_c": 1.6879e7, "slope_deg": 2.05},
                      grid={"theta_h": {"lo": 0.4, "hi": 0.6, "count": 3}})
    ```
    """
    try:
        found = find_walker(walker)
    except WalkerError as e:
        raise ConfigError(str(e)) from None
    w = found.walker
    doc: dict = {"walker": {"type": found.type}}
    for key, value in (params or {}).items():
        for sec, spec in (("params", w.params), ("contact", CONTACT_PARAMS),
                          ("ground", GROUND_PARAMS)):
            if key in spec:
                doc.setdefault(sec, {})[key] = value
                break
        else:
            allowed = sorted({*w.params, *CONTACT_PARAMS, *GROUND_PARAMS})
            raise ConfigError(f"params.{short(key)}: unknown key; allowed: {', '.join(allowed)}")
    if initial:
        doc["initial"] = dict(initial)
    if grid:
        doc["grid"] = dict(grid)
    doc.update(sections)
    return config_from_dict(doc, path=f"<{w.name}>")


def describe_keys(walker_name) -> str:
    """A table of every config key of a walker (for `jaxwalk keys`): a shipped
    walker's name, a type as `[walker] type` takes it, or a `Walker`."""
    try:
        found = find_walker(walker_name)
    except WalkerError as e:
        raise ConfigError(str(e)) from None
    walker = found.walker
    rows = [("walker.type", found.type, "-", "walker kind")]
    sections = {
        "params": walker.params, "contact": CONTACT_PARAMS, "ground": GROUND_PARAMS,
        "initial": walker.initial,
        "strategies": {k: dataclasses.replace(STRATEGY_KEYS[k], default=v)
                       for k, v in walker.strategies.items()},
        **OPTION_KEYS,
    }
    sections["cellmap"] = CELLMAP_KEYS
    sections["optimize"] = OPTIMIZE_KEYS
    sections["sweep"] = SWEEP_KEYS
    sections["refine"] = REFINE_KEYS
    for sec, spec in sections.items():
        for key, p in spec.items():
            default = "required" if p.default is None and p.kind is not list else p.default
            doc = p.doc + (f" ({p.allowed})" if p.allowed else "")
            rows.append((f"{sec}.{key}", default, p.unit, doc))
        if sec == "initial":  # the cell map's axes run over the initial variables
            rows += [(f"grid.{key}", "-", p.unit, f"cell-map axis over initial.{key}: "
                      "{ lo = .., hi = .., count = .. }") for key, p in spec.items()
                     if p.kind is float]
    rows.insert(0, ("KEY", "DEFAULT", "UNIT", "MEANING"))
    w = [max(len(str(r[i])) for r in rows) for i in range(3)]
    return "\n".join(
        f"{r[0]:<{w[0]}}  {str(r[1]):<{w[1]}}  {r[2]:<{w[2]}}  {r[3]}" for r in rows
    )


# -- parameter addressing ------------------------------------------------------------


def resolve_param(cfg, name: str, what: str = "--param", continuous: bool = True):
    """(section, key, Param spec) of a model parameter `name` (`key` or
    `section.key`) of the config's walker, continuous unless `continuous` is
    false; a ConfigError naming `what` if none."""
    sections = {"params": cfg.walker.params, "contact": CONTACT_PARAMS,
                "ground": GROUND_PARAMS}
    sec, _, key = name.rpartition(".")
    found = [s for s, spec in sections.items() if key in spec and sec in ("", s)]
    if not found:
        allowed = sorted(f"{s}.{k}" for s, spec in sections.items() for k, p in spec.items()
                         if p.kind is float)
        raise ConfigError(f"{what} {name}: the {cfg.walker.name} walker has no such "
                          f"parameter; allowed: {', '.join(allowed)}")
    sec = found[0]
    spec = sections[sec][key]
    if continuous and spec.kind is not float:
        raise ConfigError(f"{what} {sec}.{key}: not a continuous parameter "
                          f"({spec.allowed or spec.kind.__name__})")
    return sec, key, spec


def check_values(cfg, values: dict, what: str) -> None:
    """Raise a ConfigError unless the config with `values` ({"section.key": v})
    passes every check of a config (ranges, cross checks) and keeps them (no
    value derived from others in this config)."""
    for name, v in values.items():
        if not math.isfinite(v):
            raise ConfigError(f"{what} {name} = {v}: must be a finite number")
    doc = apply_overrides(copy.deepcopy(cfg.raw), [f"{k}={v!r}" for k, v in values.items()])
    new = config_from_dict(doc, path=cfg.path)
    for name, v in values.items():
        key = name.rpartition(".")[2]
        if float(new.params[key]) != float(v):
            raise ConfigError(f"{what} {name}: its value is derived from other "
                              f"parameters in this config (now {new.params[key]})")


@dataclasses.dataclass(frozen=True)
class Axis:
    """One axis of a cell map's grid: a variable of the reduced initial state and
    its values."""

    name: str
    values: np.ndarray


def parse_grid(cfg: Config) -> list[Axis]:
    """The grid axes of a config's `[grid]` section, validated."""
    grid = cfg.extra.get("grid") or {}
    if not isinstance(grid, dict) or not grid:
        raise ConfigError("[grid]: empty; give at least one axis, e.g. "
                          "theta_h = { lo = 0.4, hi = 0.6, count = 3 }")
    allowed = [k for k, p in cfg.walker.initial.items() if p.kind is float]
    axes = []
    max_cells = (cfg.extra.get("cellmap") or {}).get("max_cells",
                                                       CELLMAP_KEYS["max_cells"].default)
    n_cells, free = 1, free_memory()
    for name, spec in grid.items():
        where = f"grid.{name}"
        if name not in allowed:
            raise ConfigError(f"grid.{short(name)}: not a variable of the "
                              f"{cfg.walker.name} walker; "
                              f"allowed: {', '.join(allowed)}")
        if not isinstance(spec, dict) or set(spec) != {"lo", "hi", "count"}:
            raise ConfigError(f"{where} = {spec!r}: must be a table {{ lo = .., hi = .., "
                              "count = .. }")
        lo, hi, count = spec["lo"], spec["hi"], spec["count"]
        for key, v in (("lo", lo), ("hi", hi)):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"{where}.{key} = {v!r}: must be a finite number")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ConfigError(f"{where}.count = {count!r}: must be an integer >= 1")
        if lo > hi:
            raise ConfigError(f"{where}.lo = {lo}: must be <= {where}.hi = {hi}")
        if count == 1 and lo != hi:
            raise ConfigError(f"{where}: count = 1 needs lo == hi (got {lo}, {hi})")
        n_cells *= count  # checked before an axis is made: no 10**13-value array
        points = 8 * n_cells * (len(grid) + 2 * cfg.walker.n_q)  # the points and states
        if free is not None and points > free:
            raise ConfigError(
                f"[grid]: {n_cells} cells (up to {where}): their points and initial states "
                f"alone need {points / 2**30:.1f} GiB, more than the {free / 2**30:.1f} GiB "
                "free on this machine; use a coarser grid")
        if n_cells > max_cells:
            raise ConfigError(
                f"[grid]: {n_cells if n_cells < 10**15 else f'{n_cells:.3g}'} cells "
                f"(up to {where}), more than cellmap.max_cells = {max_cells}; use a "
                "coarser grid, or raise cellmap.max_cells")
        spec_p = cfg.walker.initial[name]
        values = np.linspace(float(lo), float(hi), count)
        for v in (values[0], values[-1]):
            if spec_p.check is not None and not spec_p.check(float(v)):
                raise ConfigError(f"{where} = {float(v)}: must be {spec_p.allowed}")
        axes.append(Axis(name, values))
    return axes
