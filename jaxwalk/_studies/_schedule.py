r"""The cell map's schedule: cells run in chunks of integration steps
(`cellmap.chunk_steps` each); after each chunk the finished cells are retired and
the ones still walking packed into fresh blocks of the sizes the devices run
best, so that the cost follows the cells still walking, not the slowest cell. A
chunk counts steps, not simulated time, so that the lanes of a block keep working
together. Checkpoints of a long run are written between chunks through the
run's folder (`jaxwalk._runs._folder`).
"""

from __future__ import annotations

import threading
import time

import jax
import numpy as np

from .. import _io
from .._config import (
    ConfigError,
)
from .._runs import _distributed
from .._sim._batch import BlockRunner, round_block, take_cells
from .._sim._rollout import finalize, running
from .._sim._strategies import (
    OUTCOME_NAMES,
    PERIODIC,
    RolloutOptions,
)
from ._early import EarlyDecision


@jax.jit
def _running_all(states, opts: RolloutOptions):
    return jax.vmap(lambda s: running(s, opts))(states)


@jax.jit
def _finalize_all(states, opts: RolloutOptions):
    return jax.vmap(lambda s: finalize(s, opts))(states)


def _running(states, opts: RolloutOptions) -> np.ndarray:
    """`jaxwalk._sim._rollout.running` for every cell of a batch of loop states (one
    compiled program per static options and shapes)."""
    return np.asarray(_running_all(states, opts))


def _put(tree, idx, sub):
    def put(a, b):
        a = np.array(a, copy=True)
        a[idx] = b
        return a

    return jax.tree.map(put, tree, sub)


class Chunks:
    """How [`run_cells`][] meets the world between chunks; the default is a
    single process that keeps nothing. A multi-process or checkpointed run passes
    its own (see `jaxwalk._studies._cellmap.cellmap`).

    - `restore(states)`: (states, simulated time reached, chunks) to carry on
      from, or None.
    - `save(states, t, chunks)`: after each chunk (it may return before what it
      keeps is written).
    - `flush()`: once the chunks are done, or stopped: wait until everything
      `save` began is written.
    - `totals(counts)`: the counts of every process summed (here: unchanged).
    - `gather(a)`: every process's array `a`, stacked (here: `a[None]`).
    """

    def restore(self, states):
        return None

    def save(self, states, t, chunks):
        pass

    def flush(self):
        pass

    def totals(self, counts):
        return counts

    def gather(self, a):
        return np.asarray(a)[None]


def _slowest(states, run, real) -> np.ndarray:
    """[the simulated time of the slowest `real` cell still running (`run`: which
    cells are; inf when none is), that of the last to end (-inf when there is no
    cell)]."""
    t = np.asarray(states.t)[real]
    act = run[real]
    return np.array([t[act].min() if act.any() else np.inf,
                     t.max() if len(t) else -np.inf])


def _reached(pairs) -> float:
    """The simulated time every cell has reached, from the [`_slowest`][] pairs of
    every process (stacked): the slowest running cell's, else the last end."""
    pairs = np.atleast_2d(pairs)
    t = pairs[:, 0].min()
    return float(t if np.isfinite(t) else max(pairs[:, 1].max(), 0.0))


def _counts(states, run, real):
    """[cells still running, then cells per outcome code] over the `real` cells."""
    oc = np.asarray(states.sw.outcome)[real]
    act = run[real]
    return np.array([int(act.sum())] + [int(np.sum(oc == c)) for c in range(len(OUTCOME_NAMES))])


# A program call's fixed cost per integration step, in lanes: a call on a block of
# b cells costs about (b + BLOCK_OVERHEAD_LANES) lane-steps (the block schedule
# weighs a smaller block's saving against it). Fitted to the rollout program's
# time per integration step at 32 to 256 cells (kneed 36 lanes, flat-foot 48:
# benchmarks/README.md, "Design measurements").
BLOCK_OVERHEAD_LANES = 40

# Full blocks from which a map also has blocks of 5/8: a third program, whose
# compilation pays only over a long run (a map that keeps most of its cells
# running in full blocks; measured on the compass and kneed maps in
# benchmarks/README.md, "Design measurements").
MID_BLOCK_FROM = 8


def block_sizes(n_cells, block, n_devices) -> tuple[int, ...]:
    """The block sizes a map of `n_cells` cells on `n_devices` devices runs its
    chunks in (largest first): `block` and 1/8 of it, and for a map of at least
    `MID_BLOCK_FROM` full blocks 5/8 of it too; each at most the cells, at least 8
    and rounded up to a multiple of 8. A map that four blocks of 1/8 per device
    hold runs in those alone (one program to compile). Two calls of 5/8 hold what
    a full block and a nearly empty one did; the smallest serves the last few
    cells."""
    big = round_block(n_cells, block)
    small = round_block(n_cells, max(8, big // 8))
    if n_cells <= 4 * small * n_devices:
        return (small,)
    sizes = {big, small}
    if n_cells >= MID_BLOCK_FROM * big:
        sizes.add(round_block(n_cells, big * 5 // 8))
    return tuple(sorted(sizes, reverse=True))


def pick_block(n_active, sizes, n_devices) -> int:
    """The block size of `sizes` that runs `n_active` cells soonest. The blocks go
    round the devices, one call at a time on each, so a chunk lasts as many calls
    as the busiest device makes, each costing its block's lanes plus
    `BLOCK_OVERHEAD_LANES`; of equal costs, the larger block."""
    def cost(b):
        n_blocks = -(-n_active // b)
        calls = -(-n_blocks // n_devices)
        return calls * (b + BLOCK_OVERHEAD_LANES), -b
    return min(sizes, key=cost)


def run_cells(model, y0s, opts: RolloutOptions, *, model_batched=False, chunk_steps=2500,
              block=256, first=False, progress=None, chunks_io: Chunks | None = None,
              real=None, log=None, early: EarlyDecision | None = None):
    """Roll out all cells with retirement between chunks of `chunk_steps`
    integration steps per cell (the first two chunks a quarter and a half of
    that); returns (result, info). With `first`, stop after the chunk in which a
    cell first becomes periodic (other cells keep the outcome they had then:
    still-walking ones end as `walking`). `chunks_io` ([`Chunks`][]) restores,
    saves and sums across processes; `real` masks the cells that count (a process
    with no cells of its own runs a stand-in); `log(line)` hears when the
    programs are being compiled; `early` ([`EarlyDecision`][]) decides cells
    that contract onto a gait found (None: the study's test only)."""
    io = chunks_io or Chunks()
    n = len(y0s)
    real = np.ones(n, bool) if real is None else np.asarray(real)
    runner = BlockRunner(model, opts, model_batched=model_batched, block=block)
    rows = np.arange(n)
    t0 = time.perf_counter()
    if log is not None:
        log(f"compiling the rollout programs for {len(runner.devs)} device(s) (loaded "
            "instead when the compile cache holds them) ...")
    states = runner.map("start", rows, np.asarray(y0s))
    t_shown, chunks = 0.0, 0
    useful = computed = 0  # integration steps of the cells, and of all lanes
    restored = io.restore(states)
    if restored is not None:
        states, t_shown, chunks = restored
    n_dev = len(runner.devs)
    sizes = block_sizes(n, block, n_dev)
    run = _running(states, opts)  # which cells still run (after each chunk)
    if not first:
        # every block size the chunks can pick as cells retire, compiled now, side
        # by side (a map stopping at its first gait compiles as it goes)
        used = sorted({pick_block(k, sizes, n_dev) for k in range(1, int(run.sum()) + 1)},
                      reverse=True)
        if len(used) > 1:
            runner.prepare("resume", rows, states, (np.int32(chunk_steps),), used)
    try:
        while True:
            _io.check_interrupt()
            active = np.flatnonzero(run)
            counts = io.totals(_counts(states, run, real))
            if progress is not None:
                progress(t_shown, int(counts[0]), counts[1:],
                         time.perf_counter() - t0 - runner.compile_s)
            if counts[0] == 0 or (first and counts[1 + PERIODIC] > 0):
                break
            # Chunks grow from chunk_steps / 4 to chunk_steps: most cells that fall do
            # so early, and are retired sooner. The schedule depends on the chunk
            # count alone, so every process (and a resumed run) keeps the same one.
            steps = max(1, min(chunk_steps, chunk_steps * 2**chunks // 4))
            if len(active):
                # Fewer cells left: smaller blocks, so that every device gets some and
                # few lanes idle; three block sizes only, to bound the compilations.
                blk = pick_block(len(active), sizes, n_dev)
                before = np.asarray(states.n_iter)[active]
                sub = runner.map("resume", rows[active], take_cells(states, active),
                                 extra=(np.int32(steps),), blk=blk)
                states = _put(states, active, sub)
                # lanes: a program call computes every lane of its block until its
                # longest cell is done (padding lanes repeat the last cell)
                did = np.asarray(sub.n_iter) - before
                for b0 in range(0, len(did), blk):
                    useful += int(did[b0:b0 + blk].sum())
                    computed += blk * int(did[b0:b0 + blk].max())
            if early is not None:  # every process, every chunk: the targets are
                states, _ = early.apply(states, active)  # gathered
            chunks += 1
            run = _running(states, opts)
            t_shown = _reached(io.gather(_slowest(states, run, real)))
            io.save(states, t_shown, chunks)
    finally:
        io.flush()  # the last checkpoint written, also when the run stops
    wall = time.perf_counter() - t0 - runner.compile_s  # compilation reported apart
    res = jax.device_get(_finalize_all(states, opts))
    return res, {"wall_s": wall, "compile_s": runner.compile_s, "chunks": chunks,
                 "lane_occupancy": useful / computed if computed else float("nan")}


class RunChunks(Chunks):
    """Checkpoints in a results folder ([`jaxwalk._runs._folder.RunFolder`][], or None for
    none) and sums across the processes of a multi-process run. This process owns
    the grid's cells `mine` (of `n`) and runs the cells `ran` (`mine`, or one
    stand-in cell when it owns none)."""

    def __init__(self, run, mine, ran, n, resume, log=None):
        self.run, self.n, self.resume = run, n, resume
        self.mine, self.ran = np.asarray(mine, np.int64), np.asarray(ran, np.int64)
        self.dist = _distributed
        self.me, self.procs = _distributed.process_index(), _distributed.process_count()
        self.log = log
        self._writer = None  # (thread, outcome) of the checkpoint being written

    def restore(self, states):
        if not self.resume or self.run is None:
            return None
        got = self.run.load_parts()
        if got is None:
            if self.log:
                self.log(f"{self.run.folder}: no chunk was finished; starting from the grid")
            return None
        chunk, parts = got
        leaves, treedef = jax.tree.flatten(states)
        full = [np.zeros((self.n,) + np.shape(a)[1:], np.asarray(a).dtype) for a in leaves]
        have = np.zeros(self.n, bool)
        for part in parts:
            cells = part["cells"]
            have[cells] = True
            for i, a in enumerate(full):
                if part[f"s{i}"].shape[1:] != a.shape[1:]:
                    raise ConfigError(f"{self.run.ckpt}: checkpoint array {i} has cells "
                                      f"of shape {part[f's{i}'].shape[1:]}, the run needs "
                                      f"{a.shape[1:]}")
                a[cells] = part[f"s{i}"]
        if not have.all():
            raise ConfigError(f"{self.run.ckpt}: the checkpoints hold {int(have.sum())} of "
                              f"the {self.n} cells")
        t_reached = float(parts[0]["meta"].get("t_reached", 0.0))
        if self.log:
            self.log(f"{self.run.folder}: resuming after chunk {chunk} (t = {t_reached:g} s "
                     "simulated)")
        return jax.tree.unflatten(treedef, [a[self.ran] for a in full]), t_reached, int(chunk)

    def save(self, states, t_reached, chunks):
        """Write the checkpoint of a chunk in a thread of its own, while the next
        chunk runs (written as it was: the chunk loop never writes into the arrays
        of a state it has passed on, it makes new ones); one at a time, in order,
        so that the one before is always whole on disk."""
        if self.run is None:
            return
        self.flush()
        keep = len(self.mine)  # the stand-in of a process without cells is not kept
        arrays = {f"s{i}": np.asarray(a)[:keep]
                  for i, a in enumerate(jax.tree.leaves(states))}
        arrays["cells"] = self.mine
        meta = {"t_reached": float(t_reached), "processes": self.procs}
        failed = []

        def write():
            try:
                self.run.save_part(self.me, chunks, arrays, meta)
            except BaseException as e:  # raised in the map's thread, by flush
                failed.append(e)

        thread = threading.Thread(target=write, name="jaxwalk-checkpoint")
        thread.start()
        self._writer = (thread, failed)

    def flush(self):
        """Wait for the checkpoint being written; raise its error, if it failed."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer[0].join()
            if writer[1]:
                raise writer[1][0]

    def totals(self, counts):
        if self.procs == 1:
            return counts
        return self.dist.allgather(np.asarray(counts, np.int64)).sum(0)

    def gather(self, a):
        if self.procs == 1:
            return np.asarray(a)[None]
        return self.dist.allgather(np.asarray(a))
