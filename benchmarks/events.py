"""A cell map with switches located in time against the same map with switches
at step ends, back to back in one process.

    python benchmarks/events.py [CONFIG] [--set k=v ...] [--order located,step-end]
                                [--repeats N] [--json]

CONFIG defaults to the bundled flat-foot walker (the study's 2560-cell grid).
The map runs twice with `jaxwalk.cellmap`, `events.locate = true` and `false`
(in `--order`), each on its own programs; the compile cache is this process's
default. Printed for each: the rollouts' wall time (compilation apart) and the
compile time, integration steps, the outcome counts and the gaits; then the
ratio of the rollout times (located over step-end), the cells whose outcome
differs (where they start: their grid values) and, gait by gait, the largest
relative difference of speed, step length and period between the two maps'
gaits matched by speed (within `cellmap.gait_tol`).

The machine's speed drifts by up to a quarter between two maps a minute apart,
more than the difference measured; `--repeats N` runs the pair N times in
turn (the programs compiled once), and the ratio printed is the median of the
N pairs' ratios, each pair's maps back to back (the rollout times of every run
printed too).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def run(cfg_path, sets, locate):
    import jaxwalk as jw

    cfg = jw.load_config(cfg_path, [*sets, f"events.locate={str(locate).lower()}"])
    t0 = time.perf_counter()
    cm = jw.cellmap(cfg, progress=lambda *a: None, log=lambda *a: None)
    whole = time.perf_counter() - t0
    return cfg, cm, whole


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config", nargs="?", default=os.path.join(HERE, "..", "configs",
                                                                "flatfoot.toml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--order", default="located,step-end",
                    help="which map runs first (default: located,step-end)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="run the pair this many times in turn (default 1); the "
                         "ratio is the median of the pairs'")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats {args.repeats}: must be at least 1")
    order = args.order.split(",")
    if sorted(order) != ["located", "step-end"]:
        ap.error(f"--order {args.order!r}: must name located and step-end once each")
    import numpy as np

    import jaxwalk as jw

    jw.configure()
    out, maps, runs = {}, {}, {name: [] for name in order}
    for rep in range(args.repeats):
        for name in order:
            print(f"[events] {name} ({rep + 1}/{args.repeats}): the map of "
                  f"{args.config} ...", file=sys.stderr, flush=True)
            cfg, cm, whole = run(args.config, args.set, name == "located")
            runs[name].append(cm.wall_s)
            if rep == 0:
                maps[name] = cm
                out[name] = {"compile_s": cm.compile_s, "whole_s": whole}
    for name in order:
        cm = maps[name]
        out[name] = {
            "rollouts_s": float(np.median(runs[name])), "runs_s": runs[name],
            **out[name],
            "integration_steps": int(np.sum(cm.integration_steps)),
            "outcomes": cm.outcome_counts(),
            "gaits": [{k: g[k] for k in ("speed", "step_length", "step_period", "cells")}
                      for g in cm.gaits],
        }
    a, b = maps["located"], maps["step-end"]
    diff = np.flatnonzero(a.outcome.ravel() != b.outcome.ravel())
    grid = np.stack([v.ravel() for v in np.meshgrid(*a.axis_values, indexing="ij")], -1)
    tol = float(cfg.extra["cellmap"]["gait_tol"])
    pairs = []
    for g in a.gaits:
        near = [h for h in b.gaits if abs(h["speed"] - g["speed"]) <= tol * abs(g["speed"])]
        if near:
            h = near[0]
            pairs.append({k: abs(g[k] - h[k]) / abs(h[k])
                          for k in ("speed", "step_length", "step_period")})
    ratios = [x / y for x, y in zip(runs["located"], runs["step-end"])]
    out["ratio_rollouts"] = float(np.median(ratios))
    out["pair_ratios"] = ratios
    out["differing_cells"] = [
        {"cell": int(c), "start": dict(zip(a.axes, map(float, grid[c]))),
         "located": jw.OUTCOME_NAMES[int(a.outcome.ravel()[c])],
         "step_end": jw.OUTCOME_NAMES[int(b.outcome.ravel()[c])]} for c in diff]
    out["gait_differences"] = pairs
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for name in order:
        r = out[name]
        each = ", ".join(f"{x:.1f}" for x in r["runs_s"])
        print(f"{name:>9}: rollouts {r['rollouts_s']:.1f} s (median of {each}), "
              f"compile {r['compile_s']:.1f} s, "
              f"{r['integration_steps']} integration steps, outcomes {r['outcomes']}")
        for g in r["gaits"]:
            print(f"{'':>11}gait {g['speed']:.6f} m/s, {g['step_length']:.6f} m, "
                  f"{g['step_period']:.6f} s ({g['cells']} cells)")
    print(f"rollouts located / step-end: {out['ratio_rollouts']:.3f} (median of the "
          f"pairs' {', '.join(f'{x:.3f}' for x in ratios)})")
    print(f"cells with another outcome: {len(diff)}")
    for d in out["differing_cells"]:
        print(f"  cell {d['cell']}: {d['start']}  located {d['located']}, step-end "
              f"{d['step_end']}")
    for k, p in enumerate(pairs):
        print(f"gait {k}: relative differences speed {p['speed']:.1e}, length "
              f"{p['step_length']:.1e}, period {p['step_period']:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
