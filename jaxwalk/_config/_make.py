"""The validated config: [`Config`][jaxwalk.Config], made from a TOML document
([`config_from_dict`][]), a file ([`load_config`][]) or Python values
([`make_config`][]): its walker found and checked, every section read against its
schema (`jaxwalk._config._schema`), defaults filled in, the cross checks run."""

from __future__ import annotations

import copy
import dataclasses
import os
from typing import Any

import numpy as np

from .._io import short
from .._sim._options import RolloutOptions
from ..walkers import WALKERS
from ..walkers._base import (
    CONTACT_PARAMS,
    GROUND_PARAMS,
    STRATEGY_KEYS,
    STRATEGY_NEEDS,
    common_checks,
    strategy_choice,
)
from ..walkers._load import WalkerError, check_model, find_walker
from ._reading import apply_overrides, read_toml
from ._schema import (
    MODEL_SECTIONS,
    OPTION_FIELDS,
    OPTION_KEYS,
    STUDY_SECTIONS,
    ConfigError,
    _coerce,
    _fmt,
    _section,
)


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
        from ._params import resolve_param  # it reads configs: imported here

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

        from ._params import resolve_param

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
