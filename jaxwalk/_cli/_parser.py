"""The command line's arguments (argparse)."""

from __future__ import annotations

import argparse
import sys

from ._commands import (
    EXIT_USAGE,
    PLOT_KINDS,
    cmd_cellmap,
    cmd_continue,
    cmd_keys,
    cmd_optimize,
    cmd_plot,
    cmd_refine,
    cmd_report,
    cmd_robustness,
    cmd_simulate,
    cmd_sweep,
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2
        print(f"jaxwalk: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


INPUT_HELP = "a config (walked to its gait) or a cellmap results folder"


def build_parser() -> argparse.ArgumentParser:
    from .._version import __version__

    p = _Parser(prog="jaxwalk", description="Periodic gaits of planar walkers in JAX.")
    p.add_argument("--version", action="version", version=f"jaxwalk {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(sp, what="config file, or a bundled config name", metavar=None,
               optional=False):
        sp.add_argument("config", help=what, metavar=metavar, nargs="?" if optional else None)
        sp.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a config value (repeatable)")
        sp.add_argument("--json", action="store_true",
                        help="print one JSON object on stdout")

    def scale(sp):
        sp.add_argument("--resume", metavar="DIR",
                        help="carry on with the killed or interrupted run in results folder "
                        "DIR (CONFIG, if given, must match the run's)")
        sp.add_argument("--coordinator", metavar="HOST:PORT",
                        help="multi-process run: the address of process 0's coordinator "
                        "(or 'auto': from SLURM / Open MPI; default: JAX_COORDINATOR_ADDRESS)")
        sp.add_argument("--num-processes", type=int, metavar="N",
                        help="multi-process run: number of processes (JAX_NUM_PROCESSES)")
        sp.add_argument("--process-id", type=int, metavar="I",
                        help="multi-process run: this process, 0..N-1 (JAX_PROCESS_ID)")

    def force(sp, what="results folder"):
        sp.add_argument("--force", action="store_true",
                        help=f"replace what the {what} holds even where it is another "
                        "config's or command's results (never a device, FIFO or socket)")

    sp = sub.add_parser("simulate", help="one rollout from the config's initial state")
    common(sp)
    sp.add_argument("--out", help="also write the result (and trajectory) as .npz")
    force(sp, "--out file")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("cellmap", help="roll out every cell of the config's [grid]")
    common(sp, what="config file, or a bundled config name (optional with --resume)",
           optional=True)
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
    force(sp)
    scale(sp)
    sp.add_argument("--first", action="store_true", help="stop at the first stable gait")
    sp.add_argument("--no-plot", action="store_true",
                    help="do not write the cell-map images into the results folder")
    sp.add_argument("--format", choices=("npz", "netcdf"), default="npz",
                    help="netcdf: also write results.nc (NetCDF-4, the grid axes as "
                         "coordinates; needs the xarray extra); npz and JSON always")
    sp.set_defaults(func=cmd_cellmap)

    sp = sub.add_parser("plot", help="draw a picture of a gait or a cell map",
                        description="Kinds: " + "; ".join(
                            f"{k}: {v}" for k, v in PLOT_KINDS.items()))
    sp.add_argument("kind", help="one of: " + ", ".join(PLOT_KINDS))
    sp.add_argument("input", help="a config (simulated first) or a saved result: a "
                    "simulate .npz, a cellmap folder or its results.npz")
    sp.add_argument("--out", help="image file (default: beside the result, or "
                    "results/CONFIG_NAME/KIND.png)")
    force(sp, "--out file")
    sp.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a config value (repeatable)")
    sp.add_argument("--by", choices=("outcome", "gait"), default=None,
                    help="cellmap: colour by outcome (default) or by gait")
    sp.add_argument("--fps", type=float, default=25.0, help="animate: frames per second")
    sp.add_argument("--speed", type=float, default=1.0,
                    help="animate: playback speed (1 = real time)")
    sp.set_defaults(func=cmd_plot)

    sp = sub.add_parser("report", help="gait metrics and the energy balance of one step "
                        "by source")
    common(sp, INPUT_HELP, "INPUT")
    sp.set_defaults(func=cmd_report)

    sp = sub.add_parser("robustness", help="largest step-up and deepest step-down the "
                        "config's gait survives")
    common(sp)
    sp.add_argument("--resolution", type=float, default=1e-3,
                    help="width of the final bracket, m (default 1e-3)")
    sp.add_argument("--per-round", type=int, default=16,
                    help="heights rolled out at once per bisection round (default 16)")
    sp.add_argument("--steps-after", type=int, default=6,
                    help="steps to complete after the block to survive (default 6)")
    sp.add_argument("--block", choices=("stone", "plateau"), default="stone",
                    help="stone: one footfall wide, the next lands past it (the "
                         "study's test, default); plateau: the new level goes on")
    sp.set_defaults(func=cmd_robustness)

    sp = sub.add_parser("refine", help="Newton refinement of a gait (a config's, or every "
                        "periodic cell of a cell map) and its Floquet multipliers")
    common(sp, INPUT_HELP, "INPUT")
    sp.add_argument("--iterations", type=int, default=6,
                    help="most Newton iterations (default 6; it stops at round-off)")
    sp.set_defaults(func=cmd_refine)

    sp = sub.add_parser("continue", help="follow the config's gait in one parameter "
                        "(pseudo-arclength through folds, or the study's scheme)")
    common(sp)
    sp.add_argument("--param", required=True, metavar="NAME",
                    help="the parameter: KEY or SECTION.KEY (e.g. ground.slope_deg)")
    sp.add_argument("--to", type=float, required=True, metavar="VALUE",
                    help="the target value")
    sp.add_argument("--method", choices=("arclength", "study"), default="arclength",
                    help="pseudo-arclength on the step map (default), or the study's "
                    "scaled steps of rollouts")
    sp.add_argument("--step", type=float, default=0.1,
                    help="arclength: first step in (section state, scaled parameter) "
                    "(default 0.1; it adapts within [0.001, 0.3])")
    sp.add_argument("--max-points", type=int, default=100,
                    help="arclength: most points on the branch (default 100)")
    sp.add_argument("--from-state", action="store_true",
                    help="arclength: start from the config's full initial state "
                    "(initial.q, initial.qd: a left footfall on the gait, stable or "
                    "not) instead of walking into the gait")
    sp.add_argument("--sensitivity", type=float, default=None,
                    help="study: the parameter's R (default: the study's value, else "
                    "10 / |start value|)")
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
    force(sp)
    sp.set_defaults(func=cmd_continue)

    sp = sub.add_parser("optimize", help="gait design: minimise the config's [optimize] "
                        "objective over its design variables")
    common(sp)
    sp.add_argument("--method", choices=("nelder-mead", "gradient", "both"),
                    default="both", help="Nelder-Mead over the study's walks, the "
                    "gradient method through the differentiable fixed point, or both "
                    "(default)")
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
    force(sp)
    sp.set_defaults(func=cmd_optimize)

    sp = sub.add_parser("sweep", help="the gait, mCOT and Froude number at each value of "
                        "the config's [sweep] parameter")
    common(sp, what="config file, or a bundled config name (optional with --resume)",
           optional=True)
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
    force(sp)
    scale(sp)
    sp.set_defaults(func=cmd_sweep)

    sp = sub.add_parser("keys", help="list every config key of a walker")
    sp.add_argument("walker", help="a walker's name (compass, flatfoot, kneed), "
                    "FILE.py:NAME or MODULE:NAME for a walker of your own")
    sp.set_defaults(func=cmd_keys)
    return p
