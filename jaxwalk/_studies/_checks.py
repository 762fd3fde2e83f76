"""Checks of a study's options that need no JAX, so that the command line can
make them before JAX is imported (a bad option answers at once)."""

from __future__ import annotations

from .._config import ConfigError


def check_arclength(ds: float, max_points: int, ds_min: float = 1e-3,
                    ds_max: float = 0.3) -> None:
    """A ConfigError (the command line's option names) unless `ds_min <= ds <=
    ds_max` and `max_points >= 1`."""
    if not (0 < ds_min <= ds <= ds_max):
        raise ConfigError(f"--step {ds}: must be in [{ds_min}, {ds_max}]")
    if max_points < 1:
        raise ConfigError(f"--max-points {max_points}: must be >= 1")
