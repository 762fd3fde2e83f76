"""Batched rollouts over many cells, split across all local devices.

`batched_rollout` is `jax.vmap(rollout)` inside a `shard_map` over a 1-D mesh of the
local devices: each device runs its own while loop over its share of the cells, so a
device whose cells have all finished stops early instead of waiting in lock-step for
the slowest cell of the whole batch. On a CPU the two (or more) cores are exposed as
separate host devices by `jax.config.update("jax_num_cpu_devices", n)` at program
start (the CLI and the tests do this); on GPUs the same code splits the cells across
the GPUs.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from ._rollout import RolloutResult, rollout
from ._strategies import DSLF, RolloutOptions

AXIS = "cells"


def _mesh(devices):
    return Mesh(np.array(devices), (AXIS,))


@functools.lru_cache(maxsize=64)
def _compiled(static, treedef_model, model_batched, n_dev, opts, phase0):
    del treedef_model  # part of the cache key only
    devices = jax.local_devices()[:n_dev]
    mesh = _mesh(devices)
    spec = PartitionSpec(AXIS)

    def local(dyn_model, y0s):
        model = eqx.combine(dyn_model, static)
        in_axes = (0 if model_batched else None, 0)
        return jax.vmap(lambda m, y: rollout(m, y, opts, phase0), in_axes=in_axes)(
            model, y0s
        )

    model_spec = spec if model_batched else PartitionSpec()
    f = jax.shard_map(
        local, mesh=mesh, in_specs=(model_spec, spec), out_specs=spec, check_vma=False
    )
    return jax.jit(f)


def prepare_batch(model, y0s, opts, *, model_batched=False, phase0=DSLF, devices=None):
    """The jitted sharded callable and its padded arguments: `(fn, args, n_cells)`.

    `fn(*args)` runs the batch; `fn.lower(*args).compile()` compiles it ahead of
    time (to time compilation apart). Rows past `n_cells` of its result are padding.
    """
    y0s = jnp.asarray(y0s, dtype=float)
    n = y0s.shape[0]
    n_dev = devices or len(jax.local_devices())
    n_dev = max(1, min(n_dev, len(jax.local_devices()), n))
    pad = (-n) % n_dev
    dyn, static = eqx.partition(model, eqx.is_array)
    if pad:
        def grow(a):
            return jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)], 0)

        y0s = grow(y0s)
        if model_batched:
            dyn = jax.tree.map(grow, dyn)
    fn = _compiled(static, jax.tree.structure(dyn), model_batched, n_dev, opts, phase0)
    return fn, (dyn, y0s), n


def batched_rollout(
    model,
    y0s,
    opts: RolloutOptions = RolloutOptions(),
    *,
    model_batched: bool = False,
    phase0: int = DSLF,
    devices: int | None = None,
) -> RolloutResult:
    """Roll out many cells at once, split across `devices` local devices.

    **Arguments:**

    - `model`: one [`Model`][jaxwalk.Model], or (with `model_batched=True`) a model
      whose arrays carry a leading batch axis of the same length as `y0s` (for
      example from `jax.vmap(walker.build)(params)`).
    - `y0s`: initial states, shape `(n_cells, 2 n_q)`.
    - `opts`: static [`RolloutOptions`][jaxwalk.RolloutOptions].
    - `devices`: number of local devices to use (default: all).

    **Returns:** a [`RolloutResult`][jaxwalk.RolloutResult] with a leading
    `n_cells` axis. Results do not depend on the number of devices: cells are
    independent and padding cells are dropped.
    """
    fn, args, n = prepare_batch(
        model, y0s, opts, model_batched=model_batched, phase0=phase0, devices=devices
    )
    return jax.tree.map(lambda a: a[:n], fn(*args))
