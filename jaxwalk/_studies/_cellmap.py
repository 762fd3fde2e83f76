"""Cell mapping (the study's step 1): every cell of a grid of reduced initial
states rolled out at once, and the distinct stable gaits that come out of it.

The grid is the product of axes over the walker's `[initial]` variables (each
with `lo`, `hi`, `count`); the other initial values come from `[initial]`. The
cells run in chunks of integration steps (`cellmap.chunk_steps` each): after each
chunk the finished cells are retired and the ones still walking are packed into
fresh blocks, so the cost follows the cells still walking, not the slowest cell.
A chunk counts steps, not simulated time, so that the lanes of a block keep
working together: a cell whose steps are long gets further in simulated time
instead of idling until a cell of short steps catches up.
Periodic cells are grouped into gaits: two cells share a gait when their average
speed, step length and step period agree to `cellmap.gait_tol` (relative). A
period-one gait of the step map is found from either foot, so left and right
steps are not told apart. Once a cell has passed the study's test, the cells
whose footfalls contract onto its footfall state are decided at once
([`EarlyDecision`][], `cellmap.decide = "early"`, the default) instead of
walking on for N_c more equal steps.

Results files: `results.npz` (per-cell arrays over the grid, readable by numpy
and by any tool that reads zip archives of .npy files) and `summary.json`. We
chose .npz plus JSON over NetCDF because it needs no library beyond numpy, keeps
the exact float64 values, and the JSON side is readable by anything.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import threading
import time
import zipfile

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _io
from .._config import (
    CELLMAP_KEYS,
    Axis,
    Config,
    ConfigError,
    apply_overrides,
    config_from_dict,
    parse_grid,
)
from .._runs import _distributed
from .._sim._batch import BlockRunner, round_block, take_cells
from .._sim._rollout import finalize, init_state, running
from .._sim._strategies import (
    OUTCOME_NAMES,
    PERIODIC,
    PHASE_NAMES,
    R_CONTRACTING,
    R_PERIODIC,
    REASON_NAMES,
    WALKING,
    RolloutOptions,
    footfall_phase,
)
from ..walkers._load import initial_spec
from ._record import Record
from ._stepmap import mirror_permutation

# The results folder: per-cell arrays and the summary
RESULTS_NPZ = "results.npz"
SUMMARY_JSON = "summary.json"

# The arrays every reader of a results.npz relies on
RESULT_ARRAYS = ("outcome", "reason", "gait_id", "n_steps", "step_speed", "gait_speed",
                 "section_state")

# Outcome names in the summary: `walking` at t_max counts as timed out.
SUMMARY_OUTCOMES = ("periodic", "fell", "timeout", "diverged")


GRID_BLOCK = 8192  # grid points whose initial states are solved at once


def grid_points(axes: list[Axis], rows) -> np.ndarray:
    """The grid's points at flat indices `rows` (C order of `axes`), (len(rows),
    n_axes), without building the whole grid."""
    idx = np.unravel_index(np.asarray(rows, np.int64), [len(a.values) for a in axes])
    return np.stack([a.values[i] for a, i in zip(axes, idx)], axis=-1).astype(float)


def grid_states(cfg: Config, axes: list[Axis]) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, n_axes), initial states (n, 2 n_q)) of the grid, C order. The
    states are solved GRID_BLOCK points at a time (a grid of fewer in one call),
    so the solve's work arrays stay those of one block however large the grid."""
    names = [a.name for a in axes]
    base = {k: v for k, v in cfg.initial.items() if k not in ("q", "qd")}
    n = int(np.prod([len(a.values) for a in axes]))

    def one(row):
        init = dict(base)
        init.update({nm: row[i] for i, nm in enumerate(names)})
        return cfg.walker.initial_state(cfg.params, init)

    solve = jax.jit(jax.vmap(one))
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


CONTRACTION = 0.9  # early decision: each distance at most this times the one before
SPARE = 2.0  # ... and the study's test predicted to pass with this many times the time
MAX_GAITS = 16  # gaits one process offers as targets of early decisions


class EarlyDecision:
    """Decides a walking cell periodic once its footfalls contract onto a gait that
    another cell has already passed the study's test in, instead of waiting for
    N_c more equal steps.

    The targets are the footfall states of the cells that passed the study's test
    (one per gait: the cell of lowest index among those whose gait statistics
    agree to `gait_tol`), mirrored to a left footfall and without the hip's x (the
    section of `jaxwalk._studies._stepmap`). A walking cell is decided, with reason
    `contracting`, when its last footfall state lies within `radius` of a target
    (largest difference of any component), each of its last `steps` distances
    to that target is at most `CONTRACTION` times the one before, and the study's
    test would pass before `t_max`: the standard deviation of its last N_c step
    speeds shrinking by the largest of those ratios per footfall reaches eps_c
    within k footfalls, and 2 k + 1 footfalls (at its mean step period) fit before
    `t_max` (so that a cell the study's test would time out stays walking). Per
    cycle (`periodicity.per = "cycle"`) the footfalls compared are a cycle apart,
    the ratios and periods are per cycle, and both footfalls of a gait's cycle are
    its targets. It takes that gait's statistics (its `recent` steps are set to the target's), so
    it groups with it; its own step records are kept. The decisions are made between chunks
    and depend only on the loop states and the chunk schedule, so they are the
    same for any devices, blocks, processes or resume; a cell decided early ends
    sooner than under the study's test (its `t_end` and step count are those at
    the end of the chunk in which it was decided).

    `index` holds the grid index of each loop state's cell (to pick targets the
    same way in every process), `real` the cells that count.
    """

    def __init__(self, model, opts: RolloutOptions, *, radius, steps, gait_tol, index,
                 real, gather=None):
        try:
            self.perm = mirror_permutation(model.structure)
        except ValueError:
            self.perm = None  # no left-right twins: compare footfalls of one lead only
        self.radius, self.steps, self.gait_tol = float(radius), int(steps), float(gait_tol)
        self.eps, self.t_max = float(opts.eps_check), float(opts.t_max)
        # per cycle, footfalls a cycle apart are compared, and each gait has a
        # target for both footfalls of its cycle
        self.stride = 2 if opts.per == "cycle" else 1
        self.index, self.real = np.asarray(index), np.asarray(real)
        self.gather = gather  # stacks every process's targets (None: one process)

    def _canon(self, y, lead):
        y = np.asarray(y)
        if self.perm is not None:
            y = np.where((np.asarray(lead) == 1)[..., None], y[..., self.perm], y)
        y = y[..., 1:]
        if self.perm is None:  # without a mirror a target holds for its own lead only
            y = np.concatenate([y, np.asarray(lead)[..., None].astype(float)], -1)
        return y

    def _group(self, idx, z, metrics):
        """One target per gait, in grid-index order (greedy on the statistics)."""
        keep: list[int] = []
        for i in np.argsort(idx, kind="stable"):
            if not np.all(np.isfinite(metrics[i])):
                continue
            if not any(np.all(np.abs(metrics[i] - metrics[k]) <= self.gait_tol
                              * np.abs(metrics[k])) for k in keep):
                keep.append(int(i))
        return idx[keep], z[keep], metrics[keep]

    def targets(self, states):
        """(grid index, footfall states `(gaits, stride, width)`, gait statistics)
        of every gait found."""
        sw, rec = states.sw, states.record
        cells = np.flatnonzero(self.real & (np.asarray(sw.reason) == R_PERIODIC))
        rows = np.asarray(sw.n_steps)[cells, None] - np.arange(self.stride)[None, :]
        z = self._canon(np.asarray(rec.section_y)[cells[:, None], rows],
                        np.asarray(rec.section_lead)[cells[:, None], rows])
        metrics = np.asarray(sw.recent)[cells].mean(1)
        idx, z, metrics = self._group(self.index[cells], z, metrics)
        if self.gather is None:
            return idx, z, metrics
        k = min(len(idx), MAX_GAITS)
        width = np.shape(rec.section_y)[-1] - 1 + (self.perm is None)
        pad_i = np.full(MAX_GAITS, -1, np.int64)
        pad_z = np.full((MAX_GAITS, self.stride, width), np.nan)
        pad_m = np.full((MAX_GAITS, 3), np.nan)
        pad_i[:k], pad_z[:k], pad_m[:k] = idx[:k], z[:k], metrics[:k]
        got = self.gather({"i": pad_i, "z": pad_z, "m": pad_m})
        i_all, z_all, m_all = (np.concatenate(got[k_]) for k_ in ("i", "z", "m"))
        ok = i_all >= 0
        return self._group(i_all[ok], z_all[ok], m_all[ok])

    def verdict(self, z, z_t, recent, t_sec, spare=SPARE):
        """Which of `c` walking cells contract onto which of `g` targets.

        `z (c, m + 1, width)`: each cell's last `steps + 1` footfall states a step
        (or a cycle) apart, oldest first, as `_canon` gives them; `z_t (g,
        width)`: the targets; `recent (c, N_c, 3)`: each cell's last step
        statistics; `t_sec (c,)`: the time of its last footfall. Returns `ok (c,
        g)`, where every test of the class holds (with `spare` times the footfalls
        the study's test is predicted to need), and the distances `d (c, g, m +
        1)` to each target."""
        d = np.max(np.abs(z[:, None] - z_t[None, :, None]), -1)  # (c, gaits, m + 1)
        ok = (d[..., -1] <= self.radius) & np.isfinite(d).all(-1)
        ok &= np.all(d[..., 1:] <= CONTRACTION * d[..., :-1], -1)
        # ... and the study's test would pass before t_max: its std of the last N_c
        # speeds shrinking by the observed ratio, with `spare` times the footfalls
        # that takes (and one more) to spare
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.max(d[..., 1:] / d[..., :-1], -1)  # (c, gaits)
            spread = np.std(recent[:, :, 2], 1)[:, None]
            need = np.where(spread < self.eps, 0.0,
                            np.ceil(np.log(self.eps / spread) / np.log(ratio)))
            period = recent[:, :, 1].mean(1)[:, None]
            ok &= np.asarray(t_sec)[:, None] + (spare * need + 1) * period <= self.t_max
        return ok, d

    def apply(self, states, active):
        """The loop states with the `active` cells that contract onto a gait
        decided; and how many were. In a multi-process run every process calls
        this after every chunk (the targets are gathered from all)."""
        _, z_t, m_t = self.targets(states)
        if len(z_t) == 0 or len(active) == 0:
            return states, 0
        # every footfall of every gait's cycle is a target of that gait
        m_t = np.repeat(m_t, self.stride, 0)
        z_t = z_t.reshape(-1, z_t.shape[-1])
        sw, rec = states.sw, states.record
        m = self.steps
        n = np.asarray(sw.n_steps)[active]
        cand = active[n >= self.stride * m + 1]  # footfalls 1.. only: row 0 is the start
        if len(cand) == 0:
            return states, 0
        n = np.asarray(sw.n_steps)[cand]
        # (c, m + 1) footfalls a step (or a cycle) apart, oldest first
        rows = n[:, None] - self.stride * np.arange(m, -1, -1)[None, :]
        z = self._canon(np.asarray(rec.section_y)[cand[:, None], rows],
                        np.asarray(rec.section_lead)[cand[:, None], rows])
        ok, d = self.verdict(z, z_t, np.asarray(sw.recent)[cand],
                             np.asarray(rec.section_t)[cand, n])
        hit = ok.any(1)
        if not hit.any():
            return states, 0
        which = np.argmin(np.where(ok, d[..., -1], np.inf), 1)[hit]
        cells = cand[hit]
        outcome = np.array(sw.outcome, copy=True)
        reason = np.array(sw.reason, copy=True)
        recent = np.array(sw.recent, copy=True)
        still = outcome[cells] == WALKING
        cells, which = cells[still], which[still]
        outcome[cells] = PERIODIC
        reason[cells] = R_CONTRACTING
        recent[cells] = m_t[which][:, None, :]
        states = eqx.tree_at(lambda s: (s.sw.outcome, s.sw.reason, s.sw.recent), states,
                             (outcome, reason, recent))
        return states, len(cells)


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


@dataclasses.dataclass
class CellMapResult(Record):
    """A cell map over a grid (arrays shaped like the grid, C order of `axes`).

    - `walker`, `axes` (names), `axis_values`: the grid.
    - `outcome`: codes (`jaxwalk.OUTCOME_NAMES`); `reason`: codes.
    - `gait_id`: index into `gaits`, -1 for cells that found no periodic gait.
    - `n_steps`, `final_speed` (average speed of the last step, NaN if none),
      `t_end` (simulated time at the end, s), `integration_steps` (accepted and
      rejected steps of the integrator), `step_speed` (grid..., S): average speed
      of each step (index k = step k; NaN where none),
      `gait_speed`, `gait_length`, `gait_period` (NaN unless periodic),
      `section_state` (grid..., 2 n_q): the state at the last Poincare section.
    - `gaits`: one dict per distinct gait (speed, step_length, step_period, cells,
      section_state), most cells first.
    - `wall_s`, `compile_s`: run and compile time.
    - `lane_occupancy`: the cells' integration steps over those computed by all
      lanes of the program calls (a lane idles once its cell is done until the
      block's longest cell is; this process's calls).
    - `config`: the merged config document (also in the results file's meta).

    Its fields also read as keys, as every study's result does ([`Record`][jaxwalk.Record]).
    """

    walker: str
    axes: list
    axis_values: list
    outcome: np.ndarray
    reason: np.ndarray
    gait_id: np.ndarray
    n_steps: np.ndarray
    final_speed: np.ndarray
    t_end: np.ndarray
    integration_steps: np.ndarray
    step_speed: np.ndarray
    gait_speed: np.ndarray
    gait_length: np.ndarray
    gait_period: np.ndarray
    section_state: np.ndarray
    gaits: list
    wall_s: float
    compile_s: float
    config: dict | None = None  # the merged config document it ran
    lane_occupancy: float = float("nan")

    @property
    def cells(self) -> int:
        return int(self.outcome.size)

    def outcome_counts(self) -> dict:
        codes = self.outcome.ravel()
        counts = {k: 0 for k in SUMMARY_OUTCOMES}
        for c in codes:
            name = OUTCOME_NAMES[int(c)]
            counts["timeout" if name == "walking" else name] += 1
        return counts

    def summary(self) -> dict:
        return {
            "walker": self.walker,
            "cells": self.cells,
            "outcomes": self.outcome_counts(),
            # periodic cells decided by contracting onto a gait found (not by the
            # study's test); see `cellmap.decide`
            "decided_early": int(np.sum(self.reason == R_CONTRACTING)),
            # what a gait's step_length and step_period are: one footfall's, or a
            # gait cycle's of two (periodicity.per)
            "per": (self.config or {}).get("periodicity", {}).get("per", "footfall"),
            "gaits": self.gaits,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "lane_occupancy": self.lane_occupancy,
            "axes": {n: [float(v) for v in vals] for n, vals in zip(self.axes, self.axis_values)},
        }

    def save(self, folder: str) -> None:
        """Write `results.npz` and `summary.json` into `folder` (created if needed;
        each file written atomically)."""
        os.makedirs(folder, exist_ok=True)
        _io.write_npz(
            os.path.join(folder, RESULTS_NPZ),
            {
                "outcome": self.outcome, "reason": self.reason, "gait_id": self.gait_id,
                "n_steps": self.n_steps, "final_speed": self.final_speed,
                "t_end": self.t_end, "integration_steps": self.integration_steps,
                "step_speed": self.step_speed,
                "gait_speed": self.gait_speed, "gait_length": self.gait_length,
                "gait_period": self.gait_period, "section_state": self.section_state,
                "outcome_names": np.array(OUTCOME_NAMES),
                "reason_names": np.array(REASON_NAMES),
                **{f"axis_{n}": v for n, v in zip(self.axes, self.axis_values)},
            },
            meta={"kind": "jaxwalk.cellmap", "walker": self.walker, "axes": self.axes,
                  "config": self.config},
        )
        _io.write_json(os.path.join(folder, SUMMARY_JSON), self.summary())

    def to_xarray(self):
        """The map as an `xarray.Dataset` (needs the `xarray` extra: `pip install
        "jaxwalk[xarray]"`): the grid axes as coordinates (with their units), one
        variable per per-cell array, `step` and `state` as the extra dimensions of
        `step_speed` and `section_state`; outcome and reason codes carry CF
        `flag_values` / `flag_meanings`; the gaits, the config and the run's
        figures are attributes (the gaits and config as JSON text)."""
        import json

        try:
            import xarray as xr
        except ImportError:
            raise ImportError("CellMapResult.to_xarray needs xarray: pip install "
                              "'jaxwalk[xarray]'") from None

        spec = initial_spec(((self.config or {}).get("walker") or {}).get("type", self.walker))
        dims = list(self.axes)
        coords = {}
        for name, values in zip(self.axes, self.axis_values):
            unit = getattr(spec.get(name), "unit", "")
            coords[name] = (name, np.asarray(values, float),
                            {"units": unit} if unit and unit != "-" else {})
        units = {"final_speed": "m/s", "t_end": "s", "gait_speed": "m/s",
                 "gait_length": "m", "gait_period": "s", "step_speed": "m/s"}
        doc = {
            "outcome": "outcome code", "reason": "reason behind the outcome",
            "gait_id": "index into the gaits attribute; -1: no gait",
            "n_steps": "steps completed", "final_speed": "average speed of the last step",
            "t_end": "simulated time at the end", "integration_steps":
            "integration steps, accepted and rejected", "step_speed":
            "average speed of each step (step k; NaN where none)", "gait_speed":
            "gait speed (periodic cells)", "gait_length": "gait step length",
            "gait_period": "gait step period", "section_state":
            "state (q, qd) at the last Poincare section",
        }
        data = {}
        for name in ("outcome", "reason", "gait_id", "n_steps", "final_speed", "t_end",
                     "integration_steps", "gait_speed", "gait_length", "gait_period"):
            data[name] = (dims, np.asarray(getattr(self, name)))
        data["step_speed"] = (dims + ["step"], np.asarray(self.step_speed))
        data["section_state"] = (dims + ["state"], np.asarray(self.section_state))
        ds = xr.Dataset(data, coords=coords)
        for name, var in ds.data_vars.items():
            var.attrs["long_name"] = doc[name]
            if name in units:
                var.attrs["units"] = units[name]
        for name, names in (("outcome", OUTCOME_NAMES), ("reason", REASON_NAMES)):
            ds[name].attrs["flag_values"] = np.arange(len(names), dtype=np.int64)
            ds[name].attrs["flag_meanings"] = " ".join(names)
        ds.attrs.update(
            title=f"jaxwalk cell map of the {self.walker} walker", walker=self.walker,
            cells=self.cells, gaits=json.dumps(self.gaits),
            config=json.dumps(self.config) if self.config is not None else "",
            wall_s=self.wall_s, compile_s=self.compile_s,
            decided_early=int(np.sum(self.reason == R_CONTRACTING)),
        )
        return ds

    def save_netcdf(self, path: str) -> None:
        """Write [`to_xarray`][]'s dataset as NetCDF-4 (written whole or not at all)."""
        ds = self.to_xarray()
        with _io.atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine="h5netcdf")


def netcdf_available() -> str | None:
    """None when NetCDF-4 can be written, else what to install."""
    try:
        import h5netcdf  # noqa: F401
        import h5py  # noqa: F401
        import xarray  # noqa: F401
    except ImportError:
        return "pip install 'jaxwalk[xarray]' (xarray, h5netcdf and h5py)"
    return None


def group_gaits(res, tol: float):
    """Gait ids per cell (-1: none) and the gait list, most cells first."""
    n = len(res.outcome)
    ids = np.full(n, -1, dtype=np.int64)
    reps: list[list[int]] = []
    metrics = np.stack([res.gait_speed, res.gait_length, res.gait_period], 1)
    for i in np.flatnonzero(res.outcome == PERIODIC):
        for g, members in enumerate(reps):
            ref = metrics[members[0]]
            if np.all(np.abs(metrics[i] - ref) <= tol * np.abs(ref)):
                members.append(i)
                ids[i] = g
                break
        else:
            reps.append([i])
            ids[i] = len(reps) - 1
    order = sorted(range(len(reps)), key=lambda g: -len(reps[g]))
    remap = {g: k for k, g in enumerate(order)}
    ids = np.array([remap[g] if g >= 0 else -1 for g in ids], dtype=np.int64)
    gaits = []
    study = np.asarray(res.reason) == R_PERIODIC
    for g in order:
        members = reps[g]
        # the statistics and footfall state come from the cells that passed the
        # study's test (a cell decided early carries its gait's statistics)
        own = [i for i in members if study[i]] or members
        mean = metrics[own].mean(0)
        rep = own[int(np.argmin(np.abs(metrics[own] - mean).sum(1)))]
        lead = int(res.section_lead[rep, res.n_steps[rep]])
        gaits.append({
            "speed": float(mean[0]), "step_length": float(mean[1]),
            "step_period": float(mean[2]), "cells": len(members),
            "section_state": [float(v) for v in res.section_y[rep, res.n_steps[rep]]],
            "section_phase": PHASE_NAMES[footfall_phase(lead)],
        })
    return ids, gaits


def read_result_files(src: str, *, with_summary: bool = True):
    """(meta, arrays, summary) of a `jaxwalk cellmap` results folder or its
    `results.npz` (`summary` None unless `with_summary`): the one reader of the
    folder's layout, for `refine`, `report` and the plots; a ConfigError (one line)
    when `src` is not one."""
    import json

    npz = os.path.join(src, RESULTS_NPZ) if os.path.isdir(src) else src
    if not os.path.exists(npz):
        raise ConfigError(f"{src}: not a cell map result (no {RESULTS_NPZ} in this "
                          "folder)" if os.path.isdir(src) else f"{src}: no such file or folder")
    if not npz.endswith(".npz"):
        raise ConfigError(f"{src}: not a cell map result (a folder of `jaxwalk cellmap` "
                          f"or its {RESULTS_NPZ})")
    try:
        with np.load(npz, allow_pickle=False) as f:
            meta = json.loads(str(f["meta_json"])) if "meta_json" in f.files else {}
            arrays = {k: f[k] for k in f.files if k != "meta_json"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise ConfigError(f"{npz}: unreadable, not a whole jaxwalk results file "
                          f"({_io.short(str(e) or type(e).__name__, 120)})") from None
    if meta.get("kind") != "jaxwalk.cellmap":
        raise ConfigError(f"{src}: a {meta.get('kind') or 'non-jaxwalk'} file, not a cell "
                          "map result")
    missing = [k for k in ("walker", "axes") if k not in meta] + [
        k for k in RESULT_ARRAYS if k not in arrays]
    if missing:
        raise ConfigError(f"{npz}: not a whole cell map result (no {', '.join(missing)} in "
                          "it); rerun the map")
    summary = None
    if with_summary:
        summ = os.path.join(os.path.dirname(npz), SUMMARY_JSON)
        if not os.path.isfile(summ):
            raise ConfigError(f"{src}: not a cell map result (no {SUMMARY_JSON} beside "
                              f"its {RESULTS_NPZ})")
        try:
            with open(summ) as f:
                summary = json.load(f)
            if not isinstance(summary, dict) or "gaits" not in summary:
                raise ValueError("no gaits in it")
        except (OSError, ValueError, UnicodeDecodeError) as e:
            raise ConfigError(f"{summ}: unreadable, not a whole cell map summary "
                              f"({_io.short(str(e), 120)})") from None
    return meta, arrays, summary


def load_result(src: str, overrides=()):
    """(config, arrays, summary) of a `jaxwalk cellmap` results folder (or its
    `results.npz`): the config it ran (with `overrides`), the per-cell arrays (flat,
    C order of the grid) and `summary.json`; a ConfigError when it is not one."""
    meta, arrays, summary = read_result_files(src)
    if not meta.get("config"):
        raise ConfigError(f"{src}: not a cell map result of this jaxwalk version")
    npz = os.path.join(src, RESULTS_NPZ) if os.path.isdir(src) else src
    cfg = config_from_dict(apply_overrides(meta["config"], overrides), path=npz)
    n = arrays["outcome"].size
    flat = {k: (v.reshape((n,) + v.shape[len(arrays["outcome"].shape):])
                if v.shape[:len(arrays["outcome"].shape)] == arrays["outcome"].shape else v)
            for k, v in arrays.items()}
    return cfg, flat, summary


def cellmap(cfg: Config, *, first=False, progress=None, run=None, resume=False,
            log=None) -> CellMapResult:
    """Cell map of a config: its walker, parameters, `[grid]` and options.

    **Arguments:**

    - `cfg`: a [`Config`][jaxwalk._config.Config] (from `load_config`) whose
      `[grid]` section defines the axes.
    - `first`: stop at the first stable gait found.
    - `progress`: called as `progress(t_sim, n_active, counts, wall_s)` after
      every chunk (`counts`: cells per outcome code, over every process); by
      default a line to the logger `"jaxwalk"` at INFO
      (`logging.basicConfig(level=logging.INFO)` shows it).
    - `run`: a [`jaxwalk._runs._folder.RunFolder`][] to write checkpoints into (None:
      none); with `resume`, carry on from its checkpoints.
    - `log`: called with a line of text when the programs are compiled and when
      the run resumes (default: the same logger).

    In a multi-process run (`jaxwalk._runs._distributed.start`) every process calls this
    with the same config; the cells are dealt out over the processes' devices and
    every process returns the whole result.

    **Returns:** a [`CellMapResult`][].
    """
    axes = parse_grid(cfg)
    opts_cm = cfg.extra.get("cellmap") or {k: p.default for k, p in CELLMAP_KEYS.items()}
    check_memory(cfg.model(), cfg.options, int(np.prod([len(a.values) for a in axes])),
                 cfg.walker.n_q)
    pts, ys = grid_states(cfg, axes)
    if progress is None:  # from Python: the logger "jaxwalk", at INFO
        progress = _progress(len(ys), _io.LOG.info, float(cfg.options.t_max))
    log = log or _io.LOG.info
    bad = ~np.all(np.isfinite(ys), axis=1)
    if bad.all():
        raise ConfigError("[grid]: no cell has a valid initial state (check the ranges)")
    n = len(ys)
    shares = _distributed.deal(n, _distributed.local_devices_all())
    mine = shares[_distributed.process_index()]
    ran = mine if len(mine) else np.zeros(1, np.int64)
    io = RunChunks(run, mine, ran, n, resume, log)
    real = np.arange(len(ran)) < len(mine)
    model = cfg.model()
    early = None
    if opts_cm.get("decide", "early") == "early":
        early = EarlyDecision(
            model, cfg.options, radius=opts_cm["early_radius"], steps=opts_cm["early_steps"],
            gait_tol=opts_cm["gait_tol"], index=ran, real=real,
            gather=_distributed.allgather if _distributed.process_count() > 1 else None)
    res, info = run_cells(model, ys[ran], cfg.options, chunk_steps=opts_cm["chunk_steps"],
                          block=opts_cm["block"], first=first, progress=progress,
                          chunks_io=io, real=real, log=log, early=early)
    res = _distributed.gather_cells(jax.tree.map(lambda a: np.asarray(a)[: len(mine)], res),
                                    mine, shares, n)
    ids, gaits = group_gaits(res, opts_cm["gait_tol"])
    shape = tuple(len(a.values) for a in axes)
    last = np.asarray(res.n_steps)
    section = np.take_along_axis(np.asarray(res.section_y), last[:, None, None], 1)[:, 0]
    final_speed = np.take_along_axis(np.asarray(res.step_speed), last[:, None], 1)[:, 0]

    def g(a):
        return np.asarray(a).reshape(shape + np.asarray(a).shape[1:])

    return CellMapResult(
        walker=cfg.walker.name, axes=[a.name for a in axes],
        axis_values=[a.values for a in axes], outcome=g(res.outcome), reason=g(res.reason),
        gait_id=g(ids), n_steps=g(res.n_steps), final_speed=g(final_speed),
        t_end=g(res.t_end),
        integration_steps=g(np.asarray(res.n_accepted) + np.asarray(res.n_rejected)),
        step_speed=g(res.step_speed),
        gait_speed=g(res.gait_speed), gait_length=g(res.gait_length),
        gait_period=g(res.gait_period), section_state=g(section), gaits=gaits,
        wall_s=info["wall_s"], compile_s=info["compile_s"], config=cfg.raw,
        lane_occupancy=info["lane_occupancy"],
    )


def _progress(n_cells, say, t_max=None):
    """A `progress` callback of [`cellmap`][] that passes one line to `say`: the
    simulated time (of `t_max`), the cells decided and by outcome, the wall time and,
    from the second chunk on, an estimate of the time left: the last chunk's wall
    time per simulated second and per cell still running, times the cells running
    now and the simulated time left. It is an upper estimate: cells keep retiring
    (most are decided long before t_max), and the first chunks carry compilation;
    one above ten times the wall time so far says nothing and is left out."""
    last = {}

    def show(t_sim, n_active, per_code, wall):
        counts = {OUTCOME_NAMES[c]: int(per_code[c]) for c in range(1, 5)}
        done = n_cells - n_active
        of = f" of {t_max:g}" if t_max else ""
        left = ""
        if t_max and last and t_sim > last["t"] and n_active and last["active"]:
            per_cell = (wall - last["wall"]) / ((t_sim - last["t"]) * last["active"])
            est = per_cell * n_active * max(t_max - t_sim, 0.0)
            left = f" | <~{est:.0f} s left" if est <= 10.0 * wall else ""
        last.update(t=t_sim, wall=wall, active=n_active)
        say(f"cellmap t = {t_sim:5.1f}{of} s simulated | {done}/{n_cells} cells "
            f"decided | periodic {counts['periodic']}, fell {counts['fell']}, timeout "
            f"{counts['timeout']}, diverged {counts['diverged']} | {wall:6.1f} s{left}")

    return show


def stderr_progress(n_cells, t_max=None, stream=None):
    """The command line's progress on stderr after every chunk: on a terminal one
    line rewritten in place with a bar of the simulated time, otherwise (a log
    file, a pipe) a line per chunk."""
    stream = stream or sys.stderr
    tty = bool(getattr(stream, "isatty", lambda: False)()) and t_max

    def say(line):
        if not tty:
            print(f"jaxwalk: {line}", file=stream, flush=True)
            return
        frac = min(max(float(line_t[0]) / float(t_max), 0.0), 1.0)
        bar = "#" * int(20 * frac) + "-" * (20 - int(20 * frac))
        stream.write(f"\r\033[Kjaxwalk: [{bar}] {line}")
        if line_t[1] == 0:  # every cell decided: the line stays
            stream.write("\n")
        stream.flush()

    line_t = [0.0, n_cells]
    inner = _progress(n_cells, say, t_max)

    def show(t_sim, n_active, per_code, wall):
        line_t[:] = [t_sim, n_active]
        inner(t_sim, n_active, per_code, wall)

    return show
