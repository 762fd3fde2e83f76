"""The kneed walker at the study's Table VII values: Newton shooting for periodic
orbits from guesses built from the study's two gaits (its Table VIII), stable or
not.

    python docs/kneed_shooting.py                      # the ten guesses below
    python docs/kneed_shooting.py --only gait2:1:1     # one guess
    python docs/kneed_shooting.py --per cycle          # on the stride map
    python docs/kneed_shooting.py --json out.json      # the results as JSON too

A guess is the footfall of the walking gait of `configs/kneed_walking.toml`
(0.7945 m/s, steps of 0.6307 m in 0.7938 s) made the study gait's: its segment
angles spread about their mean by the ratio of the step lengths (half the
study's stride over 0.6307 m) times a factor `a`, its velocities scaled by the
ratio of the speeds times a factor `v` (`gaitN:a:v`). Each guess is first walked
for 6 s at the config's tolerances (whether a walk from it falls), then all of
them are refined at once by Newton's method on the step map (`--per footfall`,
the default: period-one orbits, whose two steps mirror each other) or the
stride map (`--per cycle`: two footfalls, so period-two orbits too) at the
config's `[refine]` tolerances (rtol = atol = 1e-12), at most 10 updates each.
For each guess: the residuals, how Newton ended, and, where it ends within
1e-6 (converged, or its last update still halving), the orbit's speed, step,
period and largest multipliers, and the report of a gait cycle from it next to
the study's gaits. A guess whose map leaves its domain (an iterate from which
the walker falls before its next footfall) ends `not_finite` (the names of
`jaxwalk.internal.NewtonCode`, as `jaxwalk refine --json` gives them).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from kneed_search import STUDY as TABLE_VIII  # this folder's: the study's two gaits
from kneed_search import cycle_figures

import jaxwalk as jw

# the study's Table VIII: speed (m/s), stride (m), period (s) of a gait cycle
STUDY = {f"gait{k + 1}": (r["speed"], r["stride"], r["period"])
         for k, (_, r) in enumerate(TABLE_VIII)}
# the walking gait's step, from which the guesses are scaled
WALKING = (0.7945, 0.6307, 0.7938)
GUESSES = ["gait1:1:1", "gait2:1:1", "gait1:1:0.95", "gait1:1:1.05", "gait1:0.95:1",
           "gait1:1.05:1", "gait2:1:0.9", "gait2:1:1.1", "gait2:0.95:1", "gait2:1.05:1"]


def guess_state(name: str, y_walk: np.ndarray) -> np.ndarray:
    """The full footfall state (q, qd) of guess `gaitN:a:v` (module doc)."""
    gait, a, v = name.split(":")
    speed, stride, _ = STUDY[gait]
    q, qd = y_walk[:8].copy(), y_walk[8:].copy()
    angles = q[2:]
    mean = angles.mean()
    q[2:] = mean + (angles - mean) * (stride / 2 / WALKING[1]) * float(a)
    return np.concatenate([q, qd * (speed / WALKING[0]) * float(v)])


def walk_from(state: np.ndarray) -> str:
    """How 6 s of walking from `state` at the Table VII values end."""
    cfg = jw.load_config("configs/kneed.toml", [
        f"initial.q={[float(x) for x in state[:8]]}",
        f"initial.qd={[float(x) for x in state[8:]]}", "integrate.t_max=6.0"])
    r = jw.simulate(cfg.model(), np.asarray(cfg.initial_state()), cfg.options)
    return f"{jw.OUTCOME_NAMES[int(r.outcome)]} after {int(r.n_steps)} footfall(s)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="GUESS", help="guesses gaitN:a:v")
    ap.add_argument("--per", choices=("footfall", "cycle"), default="footfall")
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = ap.parse_args(argv)
    names = args.only or GUESSES
    for n in names:
        parts = n.split(":")
        try:
            ok = len(parts) == 3 and parts[0] in STUDY and all(
                float(x) > 0 for x in parts[1:])
        except ValueError:
            ok = False
        if not ok:
            ap.error(f"{n}: a guess is gait1:a:v or gait2:a:v (a, v positive numbers)")
    jw.configure()
    from jaxwalk.internal import NewtonCode, config_step_options

    y_walk = np.asarray(jw.load_config("configs/kneed_walking.toml").initial_state(), float)
    states = [guess_state(n, y_walk) for n in names]
    for n, s in zip(names, states):
        print(f"{n}: walked from, {walk_from(s)}", file=sys.stderr, flush=True)
    cfg = jw.load_config("configs/kneed.toml", [f"periodicity.per='{args.per}'"])
    period = STUDY["gait2"][2] / (2 if args.per == "footfall" else 1)
    r = jw.refine(cfg.model(), config_step_options(cfg, period),
                  np.stack([s[1:] for s in states]), iterations=10,
                  progress=lambda m: print(m, file=sys.stderr, flush=True))
    out = []
    for k, n in enumerate(names):
        res = {"guess": n, "residuals": [float(x) for x in r.residual[k]],
               "newton": NewtonCode(int(r.code[k])).name.lower()}
        if np.isfinite(r.final[k]) and r.final[k] < 1e-6:
            speed, length, period_k = (float(x) for x in r.figures[k])
            m = r.multipliers[k]
            y = np.concatenate([[0.0], r.u[k]])
            rep = jw.step_report(jw.load_config("configs/kneed.toml"), y, 0,
                                 period_hint=2 * period_k if args.per == "footfall"
                                 else period_k)
            res.update(speed=speed, length=length, period=period_k,
                       multipliers=[[float(z.real), float(z.imag)] for z in m[:4]],
                       section_state=[float(x) for x in y], cycle=cycle_figures(rep))
        out.append(res)
        line = f"{n}: {res['newton']}, residuals " + ", ".join(
            f"{x:.2g}" for x in res["residuals"])
        if "speed" in res:
            moduli = ", ".join(f"{abs(complex(*z)):.3g}" for z in res["multipliers"][:3])
            c = res["cycle"]
            line += (f"; {res['speed']:.4f} m/s, {res['length']:.4f} m in "
                     f"{res['period']:.4f} s, largest moduli {moduli}; a cycle: "
                     f"{c['stride']:.4f} m in {c['period']:.4f} s, mCOT {c['mcot']:.4f}, "
                     f"double support {c['ds']:.1f} %, input ankle / hip "
                     f"{c['ankle']:.1f} / {c['hip']:.1f} %, losses ankle damping / foot "
                     f"contact / knee stop {c['l_ankle']:.1f} / {c['l_foot']:.1f} / "
                     f"{c['l_knee']:.1f} %")
        print(line)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
