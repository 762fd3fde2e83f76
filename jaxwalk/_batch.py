"""Batched rollouts over many cells, spread over all local devices.

The cells are cut into blocks of `block` cells (a multiple of 8). Each block is one
call of the same compiled program, `jax.vmap(rollout)`, placed on a device in turn;
one host thread per device runs that device's blocks in turn (execution releases
the GIL), so all devices work at once, and a block whose cells have all finished
frees its device for the next block. Every cell sees
the same program with the same block shape whatever the number of devices, so the
results are bit-identical for any split. On a CPU the cores are exposed as
separate host devices by `jax.config.update("jax_num_cpu_devices", n)` at program
start (the CLI and the tests do this); on GPUs the same code spreads the blocks over
the GPUs (use a larger `block` there).
"""

from __future__ import annotations

import concurrent.futures
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._rollout import RolloutResult, rollout
from ._strategies import DSLF, RolloutOptions

LANES = 8
DEFAULT_BLOCK = 256

_CACHE: dict = {}


def _block_size(n: int, block: int | None) -> int:
    block = DEFAULT_BLOCK if block is None else int(block)
    if block < 1:
        raise ValueError(f"block = {block}: must be >= 1")
    block = min(block, n)
    return -(-block // LANES) * LANES


def _executable(static, dyn, y_blk, model_batched, opts, phase0, device):
    """The compiled block program for `device` (cached), and its compile time."""
    shapes = jax.tree.map(lambda a: (a.shape, a.dtype), (dyn, y_blk))
    key = (static, jax.tree.structure(dyn), str(shapes), model_batched, opts, phase0,
           device.id, device.platform)
    if key in _CACHE:
        return _CACHE[key], 0.0

    def block_fn(dyn_model, y0s):
        model = eqx.combine(dyn_model, static)
        in_axes = (0 if model_batched else None, 0)
        return jax.vmap(lambda m, y: rollout(m, y, opts, phase0), in_axes=in_axes)(
            model, y0s
        )

    t0 = time.perf_counter()
    args = jax.device_put((dyn, y_blk), device)
    exe = jax.jit(block_fn).lower(*args).compile()
    _CACHE[key] = exe
    return exe, time.perf_counter() - t0


def batched_rollout(
    model,
    y0s,
    opts: RolloutOptions = RolloutOptions(),
    *,
    model_batched: bool = False,
    phase0: int = DSLF,
    devices: int | None = None,
    block: int | None = None,
    timing: dict | None = None,
) -> RolloutResult:
    """Roll out many cells at once, spread over `devices` local devices.

    **Arguments:**

    - `model`: one [`Model`][jaxwalk.Model], or (with `model_batched=True`) a model
      whose arrays carry a leading batch axis of the same length as `y0s` (for
      example from `jax.vmap(walker.build)(params)`).
    - `y0s`: initial states, shape `(n_cells, 2 n_q)`.
    - `opts`: static [`RolloutOptions`][jaxwalk.RolloutOptions].
    - `devices`: number of local devices to use (default: all).
    - `block`: cells per program call (default 256, rounded up to a multiple of 8;
      smaller batches make one block).
    - `timing`: if a dict, receives `compile_s` and `run_s`.

    **Returns:** a [`RolloutResult`][jaxwalk.RolloutResult] with a leading
    `n_cells` axis (numpy arrays on the host).
    """
    y0s = jnp.asarray(y0s, dtype=float)
    n = int(y0s.shape[0])
    if n == 0:
        raise ValueError("batched_rollout: no cells (y0s is empty)")
    devs = jax.local_devices()
    n_dev = max(1, min(devices or len(devs), len(devs)))
    devs = devs[:n_dev]
    blk = _block_size(n, block)
    n_blocks = -(-n // blk)
    pad = n_blocks * blk - n
    dyn, static = eqx.partition(model, eqx.is_array)

    def grow(a):
        return jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)], 0) if pad else a

    y0s = grow(y0s)
    if model_batched:
        dyn = jax.tree.map(grow, dyn)
    # Compile (once per device), then run: one thread per device works through
    # its blocks in order (execution releases the GIL, so devices run at once).
    t_c = time.perf_counter()
    fresh = compile_batched(model, y0s, opts, model_batched=model_batched,
                            phase0=phase0, devices=n_dev, block=blk)
    compile_s = time.perf_counter() - t_c if fresh else 0.0
    blocks = []
    for b in range(n_blocks):
        device = devs[b % n_dev]
        sl = slice(b * blk, (b + 1) * blk)
        d_b = jax.tree.map(lambda a: a[sl], dyn) if model_batched else dyn
        exe, _ = _executable(static, d_b, y0s[sl], model_batched, opts, phase0, device)
        blocks.append((exe, device, d_b, y0s[sl]))

    def work(k):
        out = []
        for exe, device, d_b, y_b in blocks[k::n_dev]:
            out.append(jax.device_get(exe(*jax.device_put((d_b, y_b), device))))
        return out

    t_run = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(max_workers=n_dev) as pool:
        per_dev = list(pool.map(work, range(n_dev)))
    run_s = time.perf_counter() - t_run
    host = [per_dev[b % n_dev][b // n_dev] for b in range(n_blocks)]
    if timing is not None:
        timing.update(compile_s=compile_s, run_s=run_s)
    res = jax.tree.map(lambda *a: np.concatenate(a, 0)[:n], *host)
    return res


def compile_batched(model, y0s, opts, *, model_batched=False, phase0=DSLF,
                    devices=None, block=None) -> float:
    """Compile the block program of a batch for every device it will use, ahead of
    time and in parallel (one thread per device); returns the wall seconds spent
    (0 when everything was compiled already)."""
    y0s = jnp.asarray(y0s, dtype=float)
    n = int(y0s.shape[0])
    devs = jax.local_devices()
    devs = devs[: max(1, min(devices or len(devs), len(devs)))]
    blk = _block_size(n, block)
    dyn, static = eqx.partition(model, eqx.is_array)
    y_blk = jnp.zeros((blk,) + y0s.shape[1:])
    if model_batched:
        dyn = jax.tree.map(lambda a: jnp.zeros((blk,) + a.shape[1:], a.dtype), dyn)
    use = devs[: -(-n // blk)]
    t0 = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(max_workers=len(use)) as pool:
        spent = list(pool.map(
            lambda d: _executable(static, dyn, y_blk, model_batched, opts, phase0, d)[1],
            use,
        ))
    return time.perf_counter() - t0 if any(s > 0 for s in spent) else 0.0
