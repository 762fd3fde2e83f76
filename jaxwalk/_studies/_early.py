r"""The cell map's early decision ([`EarlyDecision`][], `cellmap.decide =
"early"`, the default): once a cell has passed the study's periodicity test,
the cells whose footfalls contract onto its footfall state are decided at once
instead of walking on for N_c more equal steps.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np

from .._sim._strategies import (
    PERIODIC,
    R_CONTRACTING,
    R_PERIODIC,
    WALKING,
    RolloutOptions,
)
from ._mapfiles import first_fit_groups
from ._section import mirror_permutation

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
    section of `jaxwalk._studies._section`). A walking cell is decided, with reason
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
        """One target per gait, in grid-index order (the cell map's gaits' rule,
        [`first_fit_groups`][jaxwalk._studies._mapfiles.first_fit_groups])."""
        _, keep = first_fit_groups(metrics, self.gait_tol, np.argsort(idx, kind="stable"))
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
