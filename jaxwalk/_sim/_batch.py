"""Batched rollouts over many cells, spread over all local devices.

The cells are cut into blocks of `block` cells (a multiple of 8). Each block is one
call of the same compiled program (`jax.vmap` of the rollout) placed on a device;
one host thread per device runs that device's blocks in turn (execution releases
the GIL), so all devices work at once, and a block whose cells have all finished
frees its device for the next block. Every cell sees the same program with the
same block shape whatever the number of devices, so the results are bit-identical
for any split. On a CPU the cores are exposed as separate host devices by
`jax.config.update("jax_num_cpu_devices", n)` at program start (the CLI and the
tests do this); on GPUs the same code spreads the blocks over the GPUs (use a
larger `block` there).

Two entry points: [`batched_rollout`][] runs every cell to its end in one go;
[`BlockRunner`][] runs cells in chunks of integration steps so that a driver (the
cell map) can retire finished cells between chunks and keep the cost following
the cells still walking.
"""

from __future__ import annotations

import concurrent.futures
import threading
import time

import equinox as eqx
import jax
import numpy as np

from ._rollout import RolloutResult, advance, check_states, init_state, rollout, running
from ._strategies import DSLF, RolloutOptions

LANES = 8
DEFAULT_BLOCK = 256

_CACHE: dict = {}
_JITTED: dict = {}
# Tracing and lowering a program run in Python and hold the GIL; compiling it,
# or loading it from the compile cache, does not. Programs prepared side by side
# take this lock in turn to trace and lower, so that one program's compilation
# or loading overlaps the next one's tracing, instead of all of them waiting for
# the interleaved tracing of all.
_LOWERING = threading.Lock()


def round_block(n: int, block: int | None) -> int:
    """Cells per program call: `block` (default 256), at most `n`, rounded up to a
    multiple of 8."""
    block = DEFAULT_BLOCK if block is None else int(block)
    if block < 1:
        raise ValueError(f"block = {block}: must be >= 1")
    block = min(block, n)
    return -(-block // LANES) * LANES


def _programs(static, model_batched, phase0):
    """The per-block programs, all vmapped over the block: `whole` (dyn, y0s,
    opts) -> result; `start` (dyn, y0s, opts) -> loop states; `resume` (dyn,
    states, opts, steps) -> loop states run on by at least `steps` integration
    steps each, or to their end (a lane stops between two `advance` calls, so it
    may run up to `opts.chunk` - 1 steps more). The options' floats
    and `steps` are arguments (traced), their static fields part of the
    program."""
    axes = 0 if model_batched else None

    def whole(dyn, y0s, opts):
        model = eqx.combine(dyn, static)
        return jax.vmap(lambda m, y: rollout(m, y, opts, phase0), in_axes=(axes, 0))(model, y0s)

    def run_until(model, s, opts, steps):
        n_stop = s.n_iter + steps

        def cond(s):
            return running(s, opts) & (s.n_iter < n_stop)

        return jax.lax.while_loop(cond, lambda s: advance(model, s, opts), s)

    def start(dyn, y0s, opts):
        model = eqx.combine(dyn, static)
        return jax.vmap(lambda m, y: init_state(m, y, opts, phase0), in_axes=(axes, 0))(
            model, y0s
        )

    def resume(dyn, states, opts, steps):
        model = eqx.combine(dyn, static)
        return jax.vmap(lambda m, s: run_until(m, s, opts, steps), in_axes=(axes, 0))(
            model, states
        )

    return {"whole": whole, "start": start, "resume": resume}


def _executable(kind, static, args, model_batched, opts, phase0, device):
    """The compiled `kind` program for these argument shapes on `device` (cached),
    and the seconds its compilation took (0 if cached). Only the static fields of
    `opts` select the program."""
    leaves, treedef = jax.tree.flatten(args)
    shapes = tuple((np.shape(a), _dtype(a)) for a in leaves)
    # the tree structure itself, hashed, not printed: printing the modules in it
    # is slow, and this runs on every program call
    program = (kind, static, treedef, shapes, model_batched, opts.static_key(), phase0)
    key = (*program, device.id, device.platform)
    if key in _CACHE:
        return _CACHE[key], 0.0
    t0 = time.perf_counter()
    # one jitted function per program, whatever the device: the other devices
    # reuse its traced jaxpr and lower it for themselves
    with _LOWERING:
        if program not in _JITTED:
            _JITTED[program] = jax.jit(_programs(static, model_batched, phase0)[kind])
        lowered = _JITTED[program].lower(*jax.device_put(args, device))
    exe = lowered.compile()
    _CACHE[key] = exe
    return exe, time.perf_counter() - t0


def _dtype(a) -> str:
    dt = getattr(a, "dtype", None)
    return (np.dtype(dt) if dt is not None else np.asarray(a).dtype).str


def _devices(devices):
    devs = jax.local_devices()
    return devs[: max(1, min(devices or len(devs), len(devs)))]


def take_cells(tree, idx):
    """The cells `idx` (indices or a slice) of a pytree of per-cell arrays, as numpy."""
    return jax.tree.map(lambda a: np.asarray(a)[idx], tree)


def _pad(tree, n_to):
    def grow(a):
        a = np.asarray(a)
        extra = n_to - a.shape[0]
        return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)], 0) if extra else a

    return jax.tree.map(grow, tree)


class BlockRunner:
    """Runs a program over cells in blocks across the local devices.

    **Arguments:**

    - `model`: a [`Model`][jaxwalk.Model] (or, with `model_batched`, one whose
      arrays have a leading cell axis).
    - `opts`, `phase0`: as [`rollout`][jaxwalk.rollout].
    - `block`: cells per program call (rounded up to a multiple of 8).
    - `devices`: number of local devices (default: all).

    `compile_s` accumulates the compilation time spent so far.
    """

    def __init__(self, model, opts: RolloutOptions, *, model_batched=False, phase0=DSLF,
                 block=None, devices=None):
        self.dyn, self.static = eqx.partition(model, eqx.is_array)
        self.opts, self.phase0 = opts, phase0
        # the float options as arguments of every program call
        self.opts_args = jax.tree.map(np.float64, opts)
        self.model_batched = model_batched
        self.block = block
        self.devs = _devices(devices)
        self.compile_s = 0.0

    def _dyn_rows(self, rows):
        if not self.model_batched:
            return self.dyn
        return jax.tree.map(lambda a: np.asarray(a)[rows], self.dyn)

    def compile(self, programs):
        """Compile each `(kind, sample_args, n_blocks)` of `programs` (the block
        size is that of `sample_args`) on every device that gets one of `n_blocks`
        blocks (None: every device): the programs in parallel (XLA compiles a
        program on one core, so two take about the time of one on two cores), each
        on the first device, then on the others, which load it from the compile
        cache where it has one (`jaxwalk._setup.share_programs_across_devices`);
        a program goes on to the next device as soon as it is ready on one, while
        the others are traced or compiled."""
        def chain(p):
            kind, sample_args, n_blocks = p
            return [_executable(kind, self.static, sample_args, self.model_batched,
                                self.opts, self.phase0, device)[1]
                    for device in self._used(n_blocks)]

        t0 = time.perf_counter()
        if len(programs) == 1:  # (on this thread: nothing to overlap)
            spent = chain(programs[0])
        else:
            with concurrent.futures.ThreadPoolExecutor(max_workers=len(programs)) as pool:
                spent = [s for per_dev in pool.map(chain, programs) for s in per_dev]
        if any(s > 0 for s in spent):
            self.compile_s += time.perf_counter() - t0

    def _used(self, n_blocks):
        """The devices that run `n_blocks` blocks: block b runs on device b mod n,
        so fewer blocks than devices leave the last devices out (and uncompiled)."""
        if n_blocks is None:
            return self.devs
        return self.devs[: max(1, min(len(self.devs), n_blocks))]

    def _jobs(self, rows, per_cell, extra, blk):
        """The argument tuples of the blocks of `blk` cells that run cells `rows`."""
        n = len(rows)
        n_blocks = -(-n // blk)
        rows = np.asarray(rows)
        rows_p = np.concatenate([rows, np.repeat(rows[-1:], n_blocks * blk - n)])
        per_cell = _pad(per_cell, n_blocks * blk)
        jobs = []
        for b in range(n_blocks):
            sl = slice(b * blk, (b + 1) * blk)
            jobs.append((self._dyn_rows(rows_p[sl]), jax.tree.map(lambda a: a[sl], per_cell),
                         self.opts_args, *extra))
        return jobs

    def prepare(self, kind, rows, per_cell, extra, sizes):
        """Compile `kind` at each block size of `sizes` ahead of its first call, all
        at once ([`compile`][]), for the cells `rows` with inputs `per_cell`
        as [`map`][] takes them."""
        first_block = [self._jobs(rows[:blk], take_cells(per_cell, slice(blk)), extra, blk)[0]
                       for blk in dict.fromkeys(sizes)]
        self.compile([(kind, args, None) for args in first_block])

    def map(self, kind, rows, per_cell, extra=(), blk=None):
        """Run program `kind` on the cells `rows` (indices into the model's cell
        axis when `model_batched`) with per-cell inputs `per_cell` (a pytree with
        a leading axis of len(rows)) and shared scalars `extra`; returns the
        outputs as numpy arrays, in the order of `rows`."""
        n = len(rows)
        blk = blk or round_block(n, self.block)
        jobs = self._jobs(rows, per_cell, extra, blk)
        n_blocks = len(jobs)
        self.compile([(kind, jobs[0], n_blocks)])
        devs = self._used(n_blocks)
        n_dev = len(devs)

        def work(k):
            out = []
            device = devs[k]
            for args in jobs[k::n_dev]:
                exe, _ = _executable(kind, self.static, args, self.model_batched,
                                     self.opts, self.phase0, device)
                out.append(jax.device_get(exe(*jax.device_put(args, device))))
            return out

        with concurrent.futures.ThreadPoolExecutor(max_workers=n_dev) as pool:
            per_dev = list(pool.map(work, range(n_dev)))
        host = [per_dev[b % n_dev][b // n_dev] for b in range(n_blocks)]
        return jax.tree.map(lambda *a: np.concatenate(a, 0)[:n], *host)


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
    - `opts`: [`RolloutOptions`][jaxwalk.RolloutOptions] (floats traced: a new
      `t_max` or tolerance reuses the compiled program).
    - `devices`: number of local devices to use (default: all).
    - `block`: cells per program call (default 256, rounded up to a multiple of 8;
      smaller batches make one block).
    - `timing`: if a dict, receives `compile_s` and `run_s`.

    **Returns:** a [`RolloutResult`][jaxwalk.RolloutResult] with a leading
    `n_cells` axis (numpy arrays on the host).
    """
    check_states(model, y0s, "batched_rollout: y0s", batched=True)
    y0s = np.asarray(y0s, dtype=float)
    n = int(y0s.shape[0])
    runner, blk = _whole_runner(model, y0s, opts, model_batched, phase0, block, devices)
    t0 = time.perf_counter()
    res = runner.map("whole", np.arange(n), y0s, blk=blk)
    if timing is not None:
        timing.update(compile_s=runner.compile_s, run_s=time.perf_counter() - t0)
    return res


def _whole_runner(model, y0s, opts, model_batched, phase0, block, devices):
    """A [`BlockRunner`][] with the `whole` program compiled for these cells, and
    the block size."""
    runner = BlockRunner(model, opts, model_batched=model_batched, phase0=phase0,
                         block=block, devices=devices)
    n = int(y0s.shape[0])
    blk = round_block(n, block)
    sample = (runner._dyn_rows(np.zeros(blk, int)), y0s[:1].repeat(blk, 0),
              runner.opts_args)
    runner.compile([("whole", sample, -(-n // blk))])
    return runner, blk

