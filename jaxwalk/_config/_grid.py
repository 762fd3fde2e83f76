r"""A cell map's grid: the `[grid]` axes over the walker's float `[initial]`
variables, checked against the walker and the machine's memory before any work.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._io import free_memory, short
from ._make import Config
from ._schema import CELLMAP_KEYS, ConfigError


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
