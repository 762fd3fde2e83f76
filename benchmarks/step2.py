"""What a user waits for in step 2: whole commands, this tree against a base
revision of jaxwalk, in the same run.

    python benchmarks/step2.py [--base REV] [--repeats 2] [--only NAME,...]
                               [--cache DIR] [--json]

The commands (each a new process, `python -m jaxwalk ...`, its output folder a
fresh temporary one):

- `refine compass`, `refine flatfoot`, `refine kneed_walking`: Newton on the
  step map from each config's gait, with its Floquet multipliers;
- `robustness flatfoot`: the largest step-up and step-down the flat-foot gait
  survives;
- `continue compass --param ground.slope_deg --to 3.0`: the README's branch.

Both versions run on the same compile cache (`--cache DIR`, default the user's
own, `~/.cache/jaxwalk` or `JAXWALK_CACHE_DIR`): every command runs once per
version to fill it (not timed: what a user's second run finds), then `--repeats`
times per version, the two versions alternating, so that the machine's drifts
fall on both. The base is checked out with `git worktree` in a temporary folder
(default `HEAD`: the last commit, against the working tree) and run from there
with its own source first on `PYTHONPATH`. Printed per command: the median wall
time (s) of each version, their ratio (this / base), the exit statuses, and the
targets of step 2's goal (refine compass 5 s, flatfoot 15 s, kneed walking 60 s;
robustness and the continuation half of the base's time).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

COMMANDS = {
    "refine compass": (["refine", "compass"], 5.0),
    "refine flatfoot": (["refine", "flatfoot"], 15.0),
    "refine kneed_walking": (["refine", "kneed_walking"], 60.0),
    "robustness flatfoot": (["robustness", "flatfoot"], None),
    "continue compass": (["continue", "compass", "--param", "ground.slope_deg",
                          "--to", "3.0"], None),
}
WRITES = ("continue",)  # commands that take --out


def run(tree: str, args: list[str], env: dict) -> tuple[float, int]:
    """Wall time (s) and exit status of `python -m jaxwalk ARGS` from `tree`."""
    out = tempfile.mkdtemp(prefix="jaxwalk-step2-")
    extra = ["--out", os.path.join(out, "r")] if args[0] in WRITES else []
    env = {**env, "PYTHONPATH": tree + os.pathsep + env.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "jaxwalk", *args, *extra], cwd=tree,
                       env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True)
    wall = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    if p.returncode != 0:
        print(f"  {' '.join(args)} in {tree}: exit {p.returncode}\n"
              + "\n".join(p.stderr.splitlines()[-5:]), file=sys.stderr)
    return wall, p.returncode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="HEAD", help="git revision to compare with")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated command names")
    ap.add_argument("--cache", default=None, help="compile cache folder")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    names = [n.strip() for n in a.only.split(",") if n.strip()] or list(COMMANDS)
    unknown = [n for n in names if n not in COMMANDS]
    if unknown:
        sys.exit(f"--only: unknown {unknown}; one of {', '.join(COMMANDS)}")
    if a.repeats < 1:
        sys.exit("--repeats: at least 1")
    env = dict(os.environ)
    if a.cache:
        env["JAXWALK_CACHE_DIR"] = a.cache
    base = tempfile.mkdtemp(prefix="jaxwalk-base-")
    subprocess.run(["git", "worktree", "add", "--detach", "-f", base, a.base], cwd=ROOT,
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rev = subprocess.run(["git", "rev-parse", "--short", a.base], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip()
    trees = {"this": ROOT, "base": base}
    rows = []
    try:
        for name in names:
            args, target = COMMANDS[name]
            print(f"{name}: filling the compile cache ...", file=sys.stderr, flush=True)
            for tree in trees.values():
                run(tree, args, env)
            times = {k: [] for k in trees}
            codes = {k: set() for k in trees}
            for i in range(a.repeats):
                for k in (("this", "base") if i % 2 == 0 else ("base", "this")):
                    wall, rc = run(trees[k], args, env)
                    times[k].append(wall)
                    codes[k].add(rc)
            med = {k: statistics.median(v) for k, v in times.items()}
            goal = target if target is not None else med["base"] / 2
            rows.append({"command": name, "this_s": med["this"], "base_s": med["base"],
                         "ratio": med["this"] / med["base"], "goal_s": goal,
                         "this_runs": times["this"], "base_runs": times["base"],
                         "exit": {k: sorted(v) for k, v in codes.items()}})
            print(f"  {name}: this {med['this']:.1f} s, base {med['base']:.1f} s "
                  f"(ratio {med['this'] / med['base']:.2f}; goal {goal:.1f} s)",
                  file=sys.stderr, flush=True)
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", base], cwd=ROOT,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        shutil.rmtree(base, ignore_errors=True)
    if a.json:
        print(json.dumps({"base": rev, "repeats": a.repeats, "rows": rows}, indent=2))
        return
    print(f"step 2, whole processes, warm compile cache; base {rev} ({a.base}), "
          f"median of {a.repeats}")
    print(f"{'command':22s} {'this (s)':>9s} {'base (s)':>9s} {'this/base':>10s} "
          f"{'goal (s)':>9s}  exit")
    for r in rows:
        failed = r["exit"]["this"] != [0] or r["exit"]["base"] != [0]
        ok = ("  FAILED: a run did not exit 0 (its error above)" if failed
              else "" if r["this_s"] <= r["goal_s"] else "  over the goal")
        print(f"{r['command']:22s} {r['this_s']:9.1f} {r['base_s']:9.1f} "
              f"{r['ratio']:10.2f} {r['goal_s']:9.1f}  {r['exit']['this']}/"
              f"{r['exit']['base']}{ok}")


if __name__ == "__main__":
    main()
