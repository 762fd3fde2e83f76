r"""The cells of a cell map: the grid's points over the walker's `[initial]`
variables, their full initial states (solved blockwise, every cell its own
reduced-state construction inside one program), and the memory a map of that
many cells needs, checked before it starts.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import _io
from .._config import (
    Axis,
    Config,
    ConfigError,
)
from .._sim._rollout import init_state
from .._sim._strategies import (
    RolloutOptions,
)

GRID_BLOCK = 8192  # grid points whose initial states are solved at once


def grid_points(axes: list[Axis], rows) -> np.ndarray:
    """The grid's points at flat indices `rows` (C order of `axes`), (len(rows),
    n_axes), without building the whole grid."""
    idx = np.unravel_index(np.asarray(rows, np.int64), [len(a.values) for a in axes])
    return np.stack([a.values[i] for a, i in zip(axes, idx)], axis=-1).astype(float)


def start_program(cfg: Config, axes: list[Axis]):
    """The jitted program of the grid's starts: points `(k, n_axes)` (the axes'
    values, in `axes`' order) to full initial states `(k, 2 n_q)`, every point's
    reduced start solved inside it (the walker's `initial_state`, vmapped)."""
    names = [a.name for a in axes]
    base = {k: v for k, v in cfg.initial.items() if k not in ("q", "qd")}

    def one(row):
        init = dict(base)
        init.update({nm: row[i] for i, nm in enumerate(names)})
        return cfg.walker.initial_state(cfg.params, init)

    return jax.jit(jax.vmap(one))


def grid_states(cfg: Config, axes: list[Axis]) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, n_axes), initial states (n, 2 n_q)) of the grid, C order. The
    states are solved GRID_BLOCK points at a time (a grid of fewer in one call),
    so the solve's work arrays stay those of one block however large the grid."""
    n = int(np.prod([len(a.values) for a in axes]))
    solve = start_program(cfg, axes)
    pts = grid_points(axes, np.arange(n))
    if n <= GRID_BLOCK:
        return pts, np.asarray(solve(jnp.asarray(pts)))
    ys = np.empty((n, 2 * cfg.walker.n_q))
    for b0 in range(0, n, GRID_BLOCK):  # the last block padded: one program
        blk = pts[b0:b0 + GRID_BLOCK]
        pad = np.concatenate([blk, np.repeat(blk[-1:], GRID_BLOCK - len(blk), 0)])
        ys[b0:b0 + len(blk)] = np.asarray(solve(jnp.asarray(pad)))[: len(blk)]
    return pts, ys


def check_memory(model, opts: RolloutOptions, n_cells: int, n_q: int) -> int:
    """The bytes a map of `n_cells` cells holds (its cells' rollout states, four
    times over: the states, the block in flight, the checkpoint being written and
    the finished result); a ConfigError before any work when that is more than
    the memory free. Returns the estimate."""
    one = jax.eval_shape(lambda y: init_state(model, y, opts),
                         jax.ShapeDtypeStruct((2 * n_q,), jnp.float64))
    per_cell = sum(int(np.prod(a.shape)) * a.dtype.itemsize for a in jax.tree.leaves(one))
    need = 4 * per_cell * int(n_cells)
    free = _io.free_memory()
    if free is not None and need > free:
        raise ConfigError(
            f"[grid]: {n_cells} cells need about {need / 2**30:.1f} GiB ({per_cell / 1024:.0f}"
            f" KiB a cell), more than the {free / 2**30:.1f} GiB free on this machine; use "
            "a coarser grid, fewer events.max_steps, or a machine with more memory")
    return need
