"""The kneed walker at the study's Table VII values: a search of what the study
leaves open (the knee stop, the lock's action, the hip law's angle, the initial
state's reading), each variant on a coarse grid over the study's ranges.

    python docs/kneed_search.py                  # every variant below
    python docs/kneed_search.py --only base c_stop=1e13
    python docs/kneed_search.py --json out.json  # the figures as JSON too

For each variant: the outcome counts over the 54 cells (3 x 3 x 3 x 2 over the
study's ranges, 15 s simulated), the median over the cells still walking of
their mean speed over the last 8 footfalls, and the report of one gait cycle
(two footfalls) from the last footfall of the cell that walked longest (a
periodic cell's gait where one is found; otherwise one cycle of a motion that
is not periodic), next to the study's two gaits. Parameters are traced, so the
variants that change only numbers share one compiled program; a variant that
changes a strategy compiles its own.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

import jaxwalk as jw

STUDY = [
    ("study, gait 1", dict(speed=1.002, stride=1.449, period=1.447, mcot=0.045, ds=8.1,
                           ankle=49.3, hip=50.7, l_ankle=28.9, l_foot=20.7, l_knee=50.4)),
    ("study, gait 2", dict(speed=0.755, stride=1.238, period=1.639, mcot=0.043, ds=8.1,
                           ankle=53.4, hip=46.6, l_ankle=23.8, l_foot=23.8, l_knee=52.4)),
]

GRID = [
    "grid.omega_right_foot.count=3", "grid.omega_right_leg.count=3",
    "grid.omega_left_leg.count=3", "grid.theta_h.count=2", "integrate.t_max=15",
]

# name -> overrides of configs/kneed.toml (every other value at Table VII)
VARIANTS = {
    "base": [],
    # the knee stop's damping, stiffness and place
    "c_stop=1e11": ["params.c_stop=1e11"],
    "c_stop=1e13": ["params.c_stop=1e13"],
    "c_stop=1e14": ["params.c_stop=1e14"],  # a stiff damper: ~15 min on two cores
    "k_stop=2e12, c_stop=1e13": ["params.k_stop=2e12", "params.c_stop=1e13"],
    "r_stop=0.03": ["params.r_stop=0.03"],
    "r_stop=0.07": ["params.r_stop=0.07"],
    "r_stop=0.1": ["params.r_stop=0.1"],
    # the lock's decay with flexion
    "c_k2=200": ["params.c_k2=200"],
    "c_k2=300": ["params.c_k2=300"],
    "c_k2=500": ["params.c_k2=500"],
    "c_k2=300, c_stop=1e13": ["params.c_k2=300", "params.c_stop=1e13"],
    # the lock's action: the trailing knee free from the other heel strike on, and
    # both knees locked throughout (no knee flexion at all)
    "unlock at heel strike": ["strategies.knee_unlock=heel_strike"],
    "unlock at heel strike, c_k2=300": ["strategies.knee_unlock=heel_strike",
                                        "params.c_k2=300"],
    "unlock at heel strike, c_stop=1e13": ["strategies.knee_unlock=heel_strike",
                                           "params.c_stop=1e13"],
    # the trailing knee held locked through the heel strike's impact, its lock
    # released at once or along a 10 ms ramp, and with a ten times stiffer stop
    "unlock at impact end": ["strategies.knee_unlock=impact_end"],
    "unlock at impact end, 10 ms ramp": ["strategies.knee_unlock=impact_end",
                                         "params.knee_release_time=0.01"],
    "unlock at impact end, 2 ms ramp": ["strategies.knee_unlock=impact_end",
                                        "params.knee_release_time=0.002"],
    "unlock at heel strike, 10 ms ramp": ["strategies.knee_unlock=heel_strike",
                                          "params.knee_release_time=0.01"],
    "unlock at impact end, 10 ms ramp, k_stop=2e12": [
        "strategies.knee_unlock=impact_end", "params.knee_release_time=0.01",
        "params.k_stop=2e12"],
    # the trailing knee freed at its foot-off or later, once its rate is below
    # params.knee_quiet_rate (not while it still rattles against its stop)
    "unlock when quiet": ["strategies.knee_unlock=quiet"],
    "unlock when quiet (0.1 rad/s), 10 ms ramp": [
        "strategies.knee_unlock=quiet", "params.knee_quiet_rate=0.1",
        "params.knee_release_time=0.01"],
    "knees always locked": ["strategies.knee_lock=always"],
    # the hip law's angle between the thighs
    "hip angle on thighs": ["strategies.hip_angle=thighs"],
    # the initial state's reading: slower trailing legs (past the grid's edge)
    "rates -1..1": ["grid.omega_right_foot.lo=-1", "grid.omega_right_foot.hi=1",
                    "grid.omega_right_leg.lo=-1", "grid.omega_right_leg.hi=1",
                    "grid.omega_left_leg.lo=-1", "grid.omega_left_leg.hi=1"],
}


def cycle_figures(rep) -> dict:
    """A cycle's figures as the study's Table VIII gives them, from its report
    (a [`GaitReport`][jaxwalk.GaitReport] per cycle): speed (m/s), stride (m),
    period (s), mCOT, and in percent the double support, the ankle and hip
    shares of the input and the ankle damping, foot contact and knee stop
    shares of the losses."""
    act, loss = rep["actuator_shares"], rep["loss_shares"]
    return dict(
        speed=rep["speed"], stride=rep["step_length"], period=rep["step_period"],
        mcot=rep["mcot"], ds=100 * rep["double_support"],
        ankle=100 * act.get("ankle push-off", 0.0), hip=100 * act.get("hip", 0.0),
        l_ankle=100 * loss.get("ankle damping", 0.0),
        l_foot=100 * loss.get("foot contact", 0.0), l_knee=100 * loss.get("knee stop", 0.0))


def row(cfg, res):
    """The variant's figures: counts and one cycle's report (or None)."""
    names = jw.OUTCOME_NAMES
    counts = {n: int(np.sum(res.outcome == k)) for k, n in enumerate(names)
              if np.any(res.outcome == k)}
    walking = res.outcome == names.index("walking")
    periodic = res.outcome == names.index("periodic")
    n = np.where(walking | periodic, res.n_steps, -1).ravel()
    out = {"counts": counts, "cells": int(n.size), "report": None, "walking_speed": None}
    # the median over the cells still walking of their mean speed over the last 8
    # footfalls: a figure that does not hang on the cycle the report picks
    speeds = res.step_speed.reshape(n.size, -1)
    means = [float(np.mean(speeds[i, k - 7: k + 1])) for i, k in enumerate(n) if k >= 8]
    if means:
        out["walking_speed"] = float(np.median(means))
    if n.max() < 2:
        return out
    i = int(np.argmax(np.where(periodic.ravel(), 10**6, 0) + n))
    state = res.section_state.reshape(n.size, -1)[i]
    lead = int(res.n_steps.ravel()[i]) % 2  # footfalls alternate, the first is the left
    try:
        rep = jw.step_report(cfg, state, lead)
    except jw.ConfigError as e:
        out["error"] = str(e)
        return out
    out["cell"] = {"index": i, "n_steps": int(n[i]), "periodic": bool(periodic.ravel()[i]),
                   "start": {a: float(np.asarray(v)[np.unravel_index(i, res.outcome.shape)[k]])
                             for k, (a, v) in enumerate(zip(res.axes, res.axis_values))}}
    out["report"] = cycle_figures(rep)
    out["losses"] = {k: v["joules"] for k, v in rep["losses"].items()}
    out["report"]["loss_j"] = rep["balance"]["dissipation"]
    return out


WEIGHT = 75.1646 * 9.81  # N: the walker's total mass (Table VII) times g


def _joules(r):
    """Ankle damping / foot contact / knee stop losses of one cycle (J)."""
    total = r["loss_j"] if "loss_j" in r else r["mcot"] * WEIGHT * r["stride"]
    return " / ".join(f"{total * r[k] / 100:.1f}" for k in ("l_ankle", "l_foot", "l_knee"))


def table(rows):
    head = ("| | speed (m/s) | stride (m) | period (s) | mCOT | double support | ankle / hip "
            "input | ankle damping / foot contact / knee stop losses | the same (J per "
            "cycle) | cells walking at "
            "15 s (periodic) | their median speed (m/s) |")
    lines = [head, "|" + "---|" * 11]
    for name, r in STUDY:
        lines.append(f"| {name} | {r['speed']:.3f} | {r['stride']:.3f} | {r['period']:.3f} | "
                     f"{r['mcot']:.3f} | {r['ds']:.1f} % | {r['ankle']:.1f} / {r['hip']:.1f} % "
                     f"| {r['l_ankle']:.1f} / {r['l_foot']:.1f} / {r['l_knee']:.1f} % "
                     f"| {_joules(r)} | | |")
    for name, out in rows.items():
        c = out["counts"]
        cells = f"{c.get('walking', 0)} ({c.get('periodic', 0)}) of {out['cells']}"
        v = out.get("walking_speed")
        cells += f" | {v:.3f}" if v is not None else " |"
        r = out["report"]
        if r is None:
            lines.append(f"| {name} |" + " |" * 8 + f" {cells} |")
            continue
        lines.append(f"| {name} | {r['speed']:.3f} | {r['stride']:.3f} | {r['period']:.3f} | "
                     f"{r['mcot']:.3f} | {r['ds']:.1f} % | {r['ankle']:.1f} / {r['hip']:.1f} % "
                     f"| {r['l_ankle']:.1f} / {r['l_foot']:.1f} / {r['l_knee']:.1f} % "
                     f"| {_joules(r)} | {cells} |")
    return "\n".join(lines)


def _progress(label, every_s=10.0):
    """A cell map's progress as a line on stderr at most every `every_s` seconds."""
    last = [-every_s]

    def say(t_sim, n_active, counts, wall_s):
        if wall_s - last[0] >= every_s:
            last[0] = wall_s
            print(f"{label}: t = {t_sim:.1f} s simulated, {n_active} cells running, "
                  f"{wall_s:.0f} s", file=sys.stderr, flush=True)

    return say


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="these variants only")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args(argv)
    names = args.only or list(VARIANTS)
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {unknown}; known: {list(VARIANTS)}")
    if args.json:
        try:  # writable before any work
            open(args.json + ".part", "w").close()
            os.remove(args.json + ".part")
        except OSError as e:
            ap.error(f"--json {args.json}: cannot be written ({e.strerror})")
    jw.configure()
    cfgs = {}
    for n in names:  # every config checked before any work
        try:
            cfgs[n] = jw.load_config("kneed", GRID + VARIANTS[n])
        except jw.ConfigError as e:
            ap.error(f"variant {n!r}: {e}")
    rows = {}
    for k, n in enumerate(names):
        t0 = time.perf_counter()
        res = jw.cellmap(cfgs[n], progress=_progress(f"[{k + 1}/{len(names)}] {n}"),
                         log=lambda s: None)
        rows[n] = row(cfgs[n], res)
        rows[n]["wall_s"] = time.perf_counter() - t0
        print(f"[{k + 1}/{len(names)}] {n}: {rows[n]['counts']} in {rows[n]['wall_s']:.0f} s",
              file=sys.stderr, flush=True)
        if args.json:  # after every variant, so a long search keeps what it has
            with open(args.json + ".part", "w") as f:
                json.dump(rows, f, indent=1)
            os.replace(args.json + ".part", args.json)
    print(table(rows))


if __name__ == "__main__":
    main()
