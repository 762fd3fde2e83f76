"""Where a cell map's work goes, and how much of it early decisions could save.

    python benchmarks/tail.py [CONFIG] [--set k=v ...] [--spares 2,1.5,1] [--json]

CONFIG defaults to the kneed walker's map (configs/kneed_walking.toml). The map
runs once with the study's periodicity test alone (`cellmap.decide = study`), on
all local devices, with every cell's full record kept. Then, from that record:

- **The work by class of cell**: the cells that fell (or diverged), that passed
  the study's test, and that were still walking at `t_max`; for each, the cells,
  the seconds they simulated and their integration steps; the step speeds of the
  first cell to pass the study's test (how the gait is approached); and the share of all
  integration steps taken after the first cell passed the test (before it no
  early decision can be made: it needs a gait found), each cell's steps spread
  evenly over its simulated time.
- **Early decisions replayed**: the map's rule (`EarlyDecision.verdict`: the last
  footfalls within `cellmap.early_radius` of a gait's footfall and contracting
  onto it, and the study's test predicted to pass before `t_max` with SPARE
  times the footfalls it needs) tried at every footfall of every cell that walks,
  not only at the ends of chunks as the map does, so its savings bound the map's
  from above. Two schedules of targets: `as found` (a gait becomes a target when
  its first cell passes the study's test, as in the map) and `from the start`
  (every gait the map finds is a target from t = 0, as if it had been refined
  before the map began); for each SPARE of `--spares` (the map's is 2): the cells
  decided, how many of them the study's test does not call periodic, the share of
  all cells on which the outcome would then agree, and the simulated seconds and
  the share of all integration steps the decisions would save.

The agreement the speed goal asks is 99.5 % of the cells; the saving bounds what
early decisions can take off the map's rollout time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def work_by_class(res, t_first):
    import numpy as np

    import jaxwalk as jw

    FELL, DIVERGED, PERIODIC = (jw.OUTCOME_NAMES.index(k)
                                for k in ("fell", "diverged", "periodic"))
    out = np.asarray(res.outcome)
    t0 = np.asarray(res.section_t)[:, 0]
    t_end = np.asarray(res.t_end)
    steps = (np.asarray(res.n_accepted) + np.asarray(res.n_rejected)).astype(np.int64)
    span = np.maximum(t_end - t0, 1e-300)
    classes = {"fell or diverged": np.isin(out, (FELL, DIVERGED)),
               "passed the study's test": out == PERIODIC,
               "walking at t_max": ~np.isin(out, (FELL, DIVERGED, PERIODIC))}
    rows = {k: dict(cells=int(m.sum()), simulated_s=float((t_end - t0)[m].sum()),
                    steps=int(steps[m].sum()),
                    share=float(steps[m].sum() / steps.sum()))
            for k, m in classes.items()}
    after = np.clip(t_end - np.maximum(t0, t_first), 0.0, None) / span
    return rows, dict(t_first=float(t_first),
                      steps_after_share=float(np.sum(steps * after) / steps.sum()),
                      cells_running_then=int(np.sum(t_end > t_first)),
                      total_steps=int(steps.sum()))


def replay(ed, res, spares, schedules, n_check):
    """The early rule at every footfall of every walking cell."""
    import numpy as np

    import jaxwalk as jw

    PERIODIC = jw.OUTCOME_NAMES.index("periodic")
    R_PERIODIC = jw.REASON_NAMES.index("periodic")
    reason, n_steps = np.asarray(res.reason), np.asarray(res.n_steps)
    sec_t, sec_y = np.asarray(res.section_t), np.asarray(res.section_y)
    lead = np.asarray(res.section_lead)
    stats = np.stack([np.asarray(res.step_length), np.asarray(res.step_period),
                      np.asarray(res.step_speed)], -1)
    t0, t_end = sec_t[:, 0], np.asarray(res.t_end)
    steps = (np.asarray(res.n_accepted) + np.asarray(res.n_rejected)).astype(np.int64)
    span = np.maximum(t_end - t0, 1e-300)
    out = np.asarray(res.outcome)
    m, stride = ed.steps, ed.stride
    passed = np.flatnonzero(reason == R_PERIODIC)
    # every cell that passed is a target from the time it passed (the map keeps one
    # per gait: more targets can only decide more cells, and sooner)
    rows_t = n_steps[passed, None] - np.arange(stride)[None, :]
    z_t = ed._canon(sec_y[passed[:, None], rows_t], lead[passed[:, None], rows_t])
    z_t = z_t.reshape(-1, z_t.shape[-1])
    found = np.repeat(t_end[passed], stride)
    results = []
    for sched in schedules:
        for spare in spares:
            decided_at = np.full(len(out), np.nan)
            for c in np.flatnonzero(n_steps >= stride * m + n_check):
                for k in range(max(stride * m + 1, n_check), n_steps[c] + 1):
                    t = sec_t[c, k]
                    if reason[c] == R_PERIODIC and k == n_steps[c]:
                        break  # the study's test itself decides here
                    avail = (np.ones(len(z_t), bool) if sched == "from the start"
                             else found <= t)
                    if not avail.any():
                        continue
                    rows = k - stride * np.arange(m, -1, -1)
                    z = ed._canon(sec_y[c, rows], lead[c, rows])[None]
                    recent = stats[c, k - n_check + 1:k + 1][None]
                    ok, _ = ed.verdict(z, z_t[avail], recent, np.array([t]),
                                       spare=spare)
                    if ok.any():
                        decided_at[c] = t
                        break
            hit = np.isfinite(decided_at)
            wrong = hit & (out != PERIODIC)
            saved_s = np.where(hit, t_end - decided_at, 0.0)
            results.append(dict(
                targets=sched, spare=spare, decided=int(hit.sum()),
                wrong=int(wrong.sum()),
                agree=float(1.0 - wrong.sum() / len(out)), saved_s=float(saved_s.sum()),
                saved_steps_share=float(np.sum(steps * saved_s / span) / steps.sum())))
            r = results[-1]
            print(f"  targets {sched:>14}, spare {spare:g}: {r['decided']:5d} cells "
                  f"decided, {r['wrong']:3d} not periodic under the study's test "
                  f"(agreement {100 * r['agree']:.2f} %), {r['saved_s']:8.1f} s "
                  "simulated "
                  f"and {100 * r['saved_steps_share']:5.1f} % of the integration steps "
                  "saved", flush=True)
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("config", nargs="?",
                    default=os.path.join(HERE, "..", "configs", "kneed_walking.toml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--spares", default="2,1.5,1", metavar="S,S",
                    help="SPARE factors of the replayed rule (the map's: 2)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    try:
        spares = [float(s) for s in args.spares.split(",")]
    except ValueError:
        sys.exit(f"--spares: {args.spares!r} is not a comma list of numbers")
    if not spares or min(spares) <= 0:
        sys.exit("--spares: each factor must be > 0")

    import jaxwalk as jw
    jw.configure()
    import jax
    import numpy as np

    from jaxwalk.internal import (
        EarlyDecision,
        grid_states,
        parse_grid,
        run_cells,
        stderr_progress,
    )

    PERIODIC = jw.OUTCOME_NAMES.index("periodic")

    cfg = jw.load_config(args.config, [*args.set, "cellmap.decide=study"])
    cm = cfg.extra["cellmap"]
    if cfg.options.per == "cycle":
        sys.exit(f"{args.config}: periodicity.per = 'cycle' is not supported here "
                 "(the replay reads the per-step statistics); use a config with "
                 "per = 'step'")
    _, ys = grid_states(cfg, parse_grid(cfg))
    n = len(ys)
    o = cfg.options
    print(f"{cfg.walker.name}: {n} cells on {len(jax.local_devices())} devices, the "
          "study's test alone", file=sys.stderr, flush=True)
    t = time.perf_counter()
    res, info = run_cells(cfg.model(), ys, o, chunk_steps=cm["chunk_steps"],
                          block=cm["block"], early=None,
                          progress=stderr_progress(n, float(o.t_max)))
    res = jax.tree.map(np.asarray, res)
    wall = time.perf_counter() - t
    out = np.asarray(res.outcome)
    t_first = float(np.min(np.asarray(res.t_end)[out == PERIODIC], initial=np.inf))
    rows, tail = work_by_class(res, t_first)
    print(f"{cfg.walker.name} map, the study's test alone: {wall:.1f} s in all "
          f"({info['wall_s']:.1f} s of rollouts), {tail['total_steps']} integration "
          "steps")
    for k, r in rows.items():
        print(f"  {k:>24}: {r['cells']:5d} cells, {r['simulated_s']:8.1f} s simulated, "
              f"{r['steps']:9d} steps ({100 * r['share']:.1f} %)")
    if np.isfinite(t_first):
        c = int(np.argmin(np.where(out == PERIODIC, np.asarray(res.t_end), np.inf)))
        sp = np.asarray(res.step_speed)[c, 1:int(res.n_steps[c]) + 1]
        print(f"  the first cell to pass (cell {c}): step speeds "
              + ", ".join(f"{v:.4f}" for v in sp) + " m/s")
    print(f"  first cell passing the study's test at {t_first:.2f} s simulated; "
          f"{tail['cells_running_then']} cells still running then; "
          f"{100 * tail['steps_after_share']:.1f} % of the integration steps come "
          "after it")
    ed = EarlyDecision(cfg.model(), o, radius=cm["early_radius"],
                       steps=cm["early_steps"], gait_tol=cm["gait_tol"],
                       index=np.arange(n), real=np.ones(n, bool))
    print("early decisions replayed at every footfall:")
    rep = replay(ed, res, spares, ("as found", "from the start"),
                                   o.n_check) if np.isfinite(t_first) \
        else []
    if not rep:
        print("  no cell passed the study's test: no gait to decide onto")
    if args.json:
        print(json.dumps(dict(walker=cfg.walker.name, cells=n, wall_s=wall,
                              rollout_s=info["wall_s"], classes=rows, tail=tail,
                              replay=rep)))


if __name__ == "__main__":
    main()
