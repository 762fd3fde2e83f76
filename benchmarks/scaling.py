"""Cells per second of one cell map on 1 and 2 processes, and on 1 and 2 devices.

    python benchmarks/scaling.py [CONFIG] [--set k=v ...] [--quick] [--json]

The same grid (CONFIG, default the bundled compass walker's 384-cell map;
`--quick`: 32 of its cells) is mapped by `jaxwalk cellmap` four ways:

- the baseline: one process with one local device (JAXWALK_CPU_DEVICES=1);
- one process with two local devices (the cores as two CPU devices);
- two processes with one device each, joined on a loopback coordinator
  (127.0.0.1, JAX's distributed runtime, collectives over gloo);
- two processes with two devices each (four devices on the machine's cores).

The figure is cells per second of the run (the whole grid over the wall time of
process 0's rollouts, compilation apart; every run shares one persistent
compilation cache, filled by a warm-up run first), the fastest of `--repeat`
runs of each way (default 2, the ways interleaved: the machine's CPU is shared),
and the ratio of each to the baseline. The end-to-end time of each command (start-up, joining, loading the
cached programs, writing the results) is printed beside it. Every run's
`results.npz` must equal the baseline's bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def _port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(config, sets, out, devices, processes, cache):
    """One `jaxwalk cellmap` over `processes` processes of `devices` devices each:
    (summary of process 0, end-to-end seconds)."""
    env = dict(os.environ, JAXWALK_CPU_DEVICES=str(devices), JAXWALK_CACHE_DIR=cache)
    base = [sys.executable, "-m", "jaxwalk", "cellmap", config, "--json", "--no-plot",
            "--out", out, *sum((["--set", s] for s in sets), [])]
    t0 = time.perf_counter()
    if processes == 1:
        cmds = [base]
    else:
        addr = f"127.0.0.1:{_port()}"
        cmds = [base + ["--coordinator", addr, "--num-processes", str(processes),
                        "--process-id", str(i)] for i in range(processes)]
    procs = [subprocess.Popen(c, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for c in cmds]
    outs = [p.communicate() for p in procs]
    wall = time.perf_counter() - t0
    for p, (_, err) in zip(procs, outs):
        if p.returncode != 0:
            sys.exit(f"scaling: a run failed (status {p.returncode}):\n{err[-3000:]}")
    return json.loads(outs[0][0]), wall


def same(a, b):
    import numpy as np

    with np.load(os.path.join(a, "results.npz")) as fa, np.load(
            os.path.join(b, "results.npz")) as fb:
        for k in fa.files:
            if k == "meta_json":
                continue
            x, y = fa[k], fb[k]
            if x.shape != y.shape or not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
                return False
    return True


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=os.path.join(HERE, "..", "configs",
                                                              "compass.toml"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--quick", action="store_true", help="32 cells of the compass grid")
    ap.add_argument("--repeat", type=int, default=2,
                    help="runs of each way; the fastest counts (the machine is shared)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    sets = list(args.set)
    if args.quick:
        sets += ["grid.theta_h.count=2", "grid.omega_right_leg.count=4",
                 "grid.omega_left_leg.count=4"]
    ways = [("1 process x 1 device", 1, 1), ("1 process x 2 devices", 2, 1),
            ("2 processes x 1 device", 1, 2), ("2 processes x 2 devices", 2, 2)]
    with tempfile.TemporaryDirectory(prefix="jaxwalk-scaling-") as tmp:
        cache = os.path.join(tmp, "cache")
        print(f"scaling: warm-up runs fill the compilation cache ({os.cpu_count()} cores) ...",
              file=sys.stderr, flush=True)
        for _, dev, procs in ways:  # every program shape each way compiles
            run(args.config, sets, os.path.join(tmp, "warm"), dev, procs, cache)
        rows = []
        rows = {name: None for name, _, _ in ways}
        for rep in range(max(1, args.repeat)):  # the ways interleaved, so that a slow
            for name, dev, procs in ways:       # spell of the machine hits all of them
                out = os.path.join(tmp, f"d{dev}p{procs}r{rep}")
                summ, wall = run(args.config, sets, out, dev, procs, cache)
                row = {"way": name, "devices": dev, "processes": procs,
                       "cells": summ["cells"], "run_s": summ["wall_s"],
                       "cells_per_s": summ["cells"] / summ["wall_s"], "end_to_end_s": wall,
                       "identical": same(out, os.path.join(tmp, "d1p1r0")),
                       "runs_s": [summ["wall_s"]]}
                if rows[name] is not None:
                    row["runs_s"] = rows[name]["runs_s"] + row["runs_s"]
                    row["identical"] = row["identical"] and rows[name]["identical"]
                    if rows[name]["run_s"] < row["run_s"]:
                        row = {**rows[name], "runs_s": row["runs_s"],
                               "identical": row["identical"]}
                rows[name] = row
                print(f"scaling: {name} (run {rep + 1}): {summ['cells'] / summ['wall_s']:.1f} "
                      "cells/s", file=sys.stderr, flush=True)
        rows = list(rows.values())
    base = rows[0]["cells_per_s"]
    for r in rows:
        r["ratio"] = r["cells_per_s"] / base
    if args.json:
        print(json.dumps({"config": args.config, "set": sets, "runs": rows}))
        return
    print(f"{'way':<26} {'cells':>6} {'run s':>8} {'cells/s':>9} {'ratio':>6} "
          f"{'end-to-end s':>13} identical  all runs (s)")
    for r in rows:
        print(f"{r['way']:<26} {r['cells']:>6} {r['run_s']:>8.2f} {r['cells_per_s']:>9.1f} "
              f"{r['ratio']:>6.2f} {r['end_to_end_s']:>13.1f} "
              f"{'yes' if r['identical'] else 'NO':>9}  "
              + ", ".join(f"{t:.1f}" for t in r["runs_s"]))


if __name__ == "__main__":
    main()
