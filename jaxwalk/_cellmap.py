"""Cell mapping (the study's step 1): every cell of a grid of reduced initial
states rolled out at once, and the distinct stable gaits that come out of it.

The grid is the product of axes over the walker's `[initial]` variables (each
with `lo`, `hi`, `count`); the other initial values come from `[initial]`. The
cells run in chunks of simulated time (`cellmap.chunk_time`): after each chunk the
finished cells are retired and the ones still walking are packed into fresh
blocks, so the cost follows the cells still walking, not the slowest cell.
Periodic cells are grouped into gaits: two cells share a gait when their average
speed, step length and step period agree to `cellmap.gait_tol` (relative). A
period-one gait of the step map is found from either foot, so left and right
steps are not told apart.

Results files: `results.npz` (per-cell arrays over the grid, readable by numpy
and by any tool that reads zip archives of .npy files) and `summary.json`. We
chose .npz plus JSON over NetCDF because it needs no library beyond numpy, keeps
the exact float64 values, and the JSON side is readable by anything.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from . import _io
from ._batch import BlockRunner, round_block
from ._config import CELLMAP_KEYS, Config, ConfigError
from ._rollout import finalize, running
from ._strategies import OUTCOME_NAMES, PERIODIC, REASON_NAMES, RolloutOptions

# Outcome names in the summary: `walking` at t_max counts as timed out.
SUMMARY_OUTCOMES = ("periodic", "fell", "timeout", "diverged")


@dataclasses.dataclass(frozen=True)
class Axis:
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
    for name, spec in grid.items():
        where = f"grid.{name}"
        if name not in allowed:
            raise ConfigError(f"{where}: not a variable of the {cfg.walker.name} walker; "
                              f"allowed: {', '.join(allowed)}")
        if not isinstance(spec, dict) or set(spec) != {"lo", "hi", "count"}:
            raise ConfigError(f"{where} = {spec!r}: must be a table {{ lo = .., hi = .., "
                              "count = .. }}")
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
        spec_p = cfg.walker.initial[name]
        values = np.linspace(float(lo), float(hi), count)
        for v in (values[0], values[-1]):
            if spec_p.check is not None and not spec_p.check(float(v)):
                raise ConfigError(f"{where} = {float(v)}: must be {spec_p.allowed}")
        axes.append(Axis(name, values))
    return axes


def grid_states(cfg: Config, axes: list[Axis]) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, n_axes), initial states (n, 2 n_q)) of the grid, C order."""
    pts = np.array(list(itertools.product(*[a.values for a in axes])), dtype=float)
    names = [a.name for a in axes]
    base = {k: v for k, v in cfg.initial.items() if k not in ("q", "qd")}

    def one(row):
        init = dict(base)
        init.update({n: row[i] for i, n in enumerate(names)})
        return cfg.walker.initial_state(cfg.params, init)

    ys = np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(pts)))
    return pts, ys


@jax.jit
def _running_all(states, opts: RolloutOptions):
    return jax.vmap(lambda s: running(s, opts))(states)


@jax.jit
def _finalize_all(states, opts: RolloutOptions):
    return jax.vmap(lambda s: finalize(s, opts))(states)


def _running(states, opts: RolloutOptions) -> np.ndarray:
    """`jaxwalk._rollout.running` for every cell of a batch of loop states (one
    compiled program per static options and shapes)."""
    return np.asarray(_running_all(states, opts))


def _take(tree, idx):
    return jax.tree.map(lambda a: np.asarray(a)[idx], tree)


def _put(tree, idx, sub):
    def put(a, b):
        a = np.array(a, copy=True)
        a[idx] = b
        return a

    return jax.tree.map(put, tree, sub)


class Chunks:
    """How [`run_cells`][] meets the world between chunks; the default is a
    single process that keeps nothing. A multi-process or checkpointed run passes
    its own (see `jaxwalk._cellmap.cellmap`).

    - `restore(states)`: (states, t_until, chunks) to carry on from, or None.
    - `save(states, t_until, chunks)`: after each chunk.
    - `totals(counts)`: the counts of every process summed (here: unchanged).
    """

    def restore(self, states):
        return None

    def save(self, states, t_until, chunks):
        pass

    def totals(self, counts):
        return counts


def _counts(states, opts, real):
    """[cells still running, then cells per outcome code] over the `real` cells."""
    oc = np.asarray(states.sw.outcome)[real]
    act = _running(states, opts)[real]
    return np.array([int(act.sum())] + [int(np.sum(oc == c)) for c in range(len(OUTCOME_NAMES))])


def run_cells(model, y0s, opts: RolloutOptions, *, model_batched=False, chunk_time=0.5,
              block=256, first=False, progress=None, chunks_io: Chunks | None = None,
              real=None, log=None):
    """Roll out all cells with retirement between chunks of `chunk_time` simulated
    seconds; returns (result, info). With `first`, stop after the chunk in which a
    cell first becomes periodic (other cells keep the outcome they had then:
    still-walking ones end as `walking`). `chunks_io` ([`Chunks`][]) restores,
    saves and sums across processes; `real` masks the cells that count (a process
    with no cells of its own runs a stand-in); `log(line)` hears when the
    programs are being compiled."""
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
    t_until, chunks = 0.0, 0
    restored = io.restore(states)
    if restored is not None:
        states, t_until, chunks = restored
    big = round_block(n, block)
    small = max(8, big // 8)
    while True:
        _io.check_interrupt()
        active = np.flatnonzero(_running(states, opts))
        counts = io.totals(_counts(states, opts, real))
        if progress is not None:
            progress(t_until, int(counts[0]), counts[1:],
                     time.perf_counter() - t0 - runner.compile_s)
        if counts[0] == 0 or (first and counts[1 + PERIODIC] > 0):
            break
        # Chunks grow from chunk_time / 4 to chunk_time: most cells that fall do
        # so early, and are retired sooner. The schedule depends on the chunk
        # count alone, so every process (and a resumed run) keeps the same one.
        t_until += min(chunk_time, chunk_time / 4 * 2**chunks)
        if len(active):
            # Few cells left: small blocks, so that every device gets some and few
            # lanes idle; two block sizes only, to bound the compilations.
            blk = big if len(active) > 4 * small * len(runner.devs) else small
            sub = runner.map("resume", rows[active], _take(states, active),
                             extra=(np.float64(t_until),), blk=blk)
            states = _put(states, active, sub)
        chunks += 1
        io.save(states, t_until, chunks)
    wall = time.perf_counter() - t0 - runner.compile_s  # compilation reported apart
    res = jax.device_get(_finalize_all(states, opts))
    return res, {"wall_s": wall, "compile_s": runner.compile_s, "chunks": chunks}


class RunChunks(Chunks):
    """Checkpoints in a results folder ([`jaxwalk._runs.RunFolder`][], or None for
    none) and sums across the processes of a multi-process run. This process owns
    the grid's cells `mine` (of `n`) and runs the cells `ran` (`mine`, or one
    stand-in cell when it owns none)."""

    def __init__(self, run, mine, ran, n, resume, log=None):
        from . import _distributed

        self.run, self.n, self.resume = run, n, resume
        self.mine, self.ran = np.asarray(mine, np.int64), np.asarray(ran, np.int64)
        self.dist = _distributed
        self.me, self.procs = _distributed.process_index(), _distributed.process_count()
        self.log = log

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
        t_until = float(parts[0]["meta"]["t_until"])
        if self.log:
            self.log(f"{self.run.folder}: resuming after chunk {chunk} (t = {t_until:g} s "
                     "simulated)")
        return jax.tree.unflatten(treedef, [a[self.ran] for a in full]), t_until, int(chunk)

    def save(self, states, t_until, chunks):
        if self.run is None:
            return
        keep = len(self.mine)  # the stand-in of a process without cells is not kept
        arrays = {f"s{i}": np.asarray(a)[:keep] for i, a in enumerate(jax.tree.leaves(states))}
        arrays["cells"] = self.mine
        self.run.save_part(self.me, chunks, arrays,
                           {"t_until": float(t_until), "processes": self.procs})

    def totals(self, counts):
        if self.procs == 1:
            return counts
        return self.dist.allgather(np.asarray(counts, np.int64)).sum(0)


@dataclasses.dataclass
class CellMapResult:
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
    - `config`: the merged config document (also in the results file's meta).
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
            "gaits": self.gaits,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "axes": {n: [float(v) for v in vals] for n, vals in zip(self.axes, self.axis_values)},
        }

    def save(self, folder: str) -> None:
        """Write `results.npz` and `summary.json` into `folder` (created if needed;
        each file written atomically)."""
        os.makedirs(folder, exist_ok=True)
        _io.write_npz(
            os.path.join(folder, "results.npz"),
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
        _io.write_json(os.path.join(folder, "summary.json"), self.summary())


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
    for g in order:
        members = reps[g]
        mean = metrics[members].mean(0)
        rep = members[int(np.argmin(np.abs(metrics[members] - mean).sum(1)))]
        lead = int(res.section_lead[rep, res.n_steps[rep]])
        gaits.append({
            "speed": float(mean[0]), "step_length": float(mean[1]),
            "step_period": float(mean[2]), "cells": len(members),
            "section_state": [float(v) for v in res.section_y[rep, res.n_steps[rep]]],
            "section_phase": "DSRF" if lead == 1 else "DSLF",
        })
    return ids, gaits


def load_result(src: str, overrides=()):
    """(config, arrays, summary) of a `jaxwalk cellmap` results folder (or its
    `results.npz`): the config it ran (with `overrides`), the per-cell arrays (flat,
    C order of the grid) and `summary.json`; a ConfigError when it is not one."""
    import json

    from ._config import apply_overrides, config_from_dict

    folder = src if os.path.isdir(src) else os.path.dirname(src)
    npz = os.path.join(folder, "results.npz")
    summ = os.path.join(folder, "summary.json")
    if not (os.path.isfile(npz) and os.path.isfile(summ)):
        raise ConfigError(f"{src}: not a cell map result (no results.npz and summary.json)")
    with np.load(npz) as f:
        meta = json.loads(str(f["meta_json"])) if "meta_json" in f.files else {}
        arrays = {k: f[k] for k in f.files if k != "meta_json"}
    if meta.get("kind") != "jaxwalk.cellmap" or not meta.get("config"):
        raise ConfigError(f"{src}: not a cell map result of this jaxwalk version")
    cfg = config_from_dict(apply_overrides(meta["config"], overrides), path=npz)
    with open(summ) as f:
        summary = json.load(f)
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
      every chunk (`counts`: cells per outcome code, over every process).
    - `run`: a [`jaxwalk._runs.RunFolder`][] to write checkpoints into (None:
      none); with `resume`, carry on from its checkpoints.
    - `log`: called with a line of text when the programs are compiled and when
      the run resumes.

    In a multi-process run (`jaxwalk._distributed.start`) every process calls this
    with the same config; the cells are dealt out over the processes' devices and
    every process returns the whole result.

    **Returns:** a [`CellMapResult`][].
    """
    from . import _distributed

    axes = parse_grid(cfg)
    opts_cm = cfg.extra.get("cellmap") or {k: p.default for k, p in CELLMAP_KEYS.items()}
    pts, ys = grid_states(cfg, axes)
    bad = ~np.all(np.isfinite(ys), axis=1)
    if bad.all():
        raise ConfigError("[grid]: no cell has a valid initial state (check the ranges)")
    n = len(ys)
    shares = _distributed.deal(n, _distributed.local_devices_all())
    mine = shares[_distributed.process_index()]
    ran = mine if len(mine) else np.zeros(1, np.int64)
    io = RunChunks(run, mine, ran, n, resume, log)
    res, info = run_cells(cfg.model(), ys[ran], cfg.options, chunk_time=opts_cm["chunk_time"],
                          block=opts_cm["block"], first=first, progress=progress,
                          chunks_io=io, real=np.arange(len(ran)) < len(mine), log=log)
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
    )


def stderr_progress(n_cells):
    def show(t_sim, n_active, per_code, wall):
        counts = {OUTCOME_NAMES[c]: int(per_code[c]) for c in range(1, 5)}
        done = n_cells - n_active
        print(f"jaxwalk: cellmap t = {t_sim:5.1f} s simulated | {done}/{n_cells} cells "
              f"decided | periodic {counts['periodic']}, fell {counts['fell']}, timeout "
              f"{counts['timeout']}, diverged {counts['diverged']} | {wall:6.1f} s",
              file=sys.stderr, flush=True)

    return show
