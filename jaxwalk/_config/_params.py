r"""Addressing a config's model parameters by name (`key` or `section.key`) and
checking new values of them, for sweeps, continuation and design.
"""

from __future__ import annotations

import copy
import math

from ..walkers._base import (
    CONTACT_PARAMS,
    GROUND_PARAMS,
)
from ._make import config_from_dict
from ._reading import apply_overrides
from ._schema import ConfigError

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
