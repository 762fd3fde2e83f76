r"""The table of every config key of a walker (`jaxwalk keys`).
"""

from __future__ import annotations

import dataclasses

from ..walkers._base import (
    CONTACT_PARAMS,
    GROUND_PARAMS,
    STRATEGY_KEYS,
)
from ..walkers._load import WalkerError, find_walker
from ._schema import (
    CELLMAP_KEYS,
    OPTIMIZE_KEYS,
    OPTION_KEYS,
    REFINE_KEYS,
    SWEEP_KEYS,
    ConfigError,
)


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
