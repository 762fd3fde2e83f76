"""Cell mapping (the study's step 1): every cell of a grid of reduced initial
states rolled out at once, and the distinct stable gaits that come out of it.

[`cellmap`][] puts together the rooms of a map: its cells and their initial
states (`jaxwalk._studies._cellgrid`), the schedule of chunks and blocks
(`jaxwalk._studies._schedule`), the early decision
([`EarlyDecision`][jaxwalk._studies._early.EarlyDecision]), the result and its
files ([`CellMapResult`][jaxwalk.CellMapResult], `jaxwalk._studies._mapfiles`)
and the progress lines (`jaxwalk._studies._progress`).

Periodic cells are grouped into gaits: two cells share a gait when their average
speed, step length and step period agree to `cellmap.gait_tol` (relative). A
period-one gait of the step map is found from either foot, so left and right
steps are not told apart.
"""

from __future__ import annotations

import jax
import numpy as np

from .. import _io
from .._config import (
    CELLMAP_KEYS,
    Config,
    ConfigError,
    parse_grid,
)
from .._runs import _distributed
from ._cellgrid import check_memory, grid_states
from ._early import EarlyDecision
from ._mapfiles import CellMapResult, group_gaits
from ._progress import map_progress
from ._schedule import RunChunks, run_cells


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

    **Returns:** a [`CellMapResult`][jaxwalk.CellMapResult].
    """
    axes = parse_grid(cfg)
    opts_cm = cfg.extra.get("cellmap") or {k: p.default for k, p in CELLMAP_KEYS.items()}
    check_memory(cfg.model(), cfg.options, int(np.prod([len(a.values) for a in axes])),
                 cfg.walker.n_q)
    pts, ys = grid_states(cfg, axes)
    if progress is None:  # from Python: the logger "jaxwalk", at INFO
        progress = map_progress(len(ys), _io.LOG.info, float(cfg.options.t_max))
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
