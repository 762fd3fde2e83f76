"""The commands: each reads its arguments, runs the library and prints or writes
the results. Each imports JAX and the library's numerics where it runs, so that
`jaxwalk --help`, `jaxwalk keys` and a wrong argument answer before JAX loads."""

from __future__ import annotations

import contextlib
import json
import sys
import time

import numpy as np

from .. import _io
from ._text import print_branch, print_cellmap, print_multipliers, print_sweep

EXIT_USAGE = 2


def log(msg: str) -> None:
    print(f"jaxwalk: {msg}", file=sys.stderr, flush=True)


def cmd_simulate(args) -> int:
    import jax

    from .._sim._rollout import compile_simulate

    cfg = _load(args.config, args.set)
    if args.out:
        _io.check_writable(args.out)
    model = cfg.model()
    y0 = cfg.initial_state()
    log(f"{cfg.walker.name}: compiling the rollout ...")
    t0 = time.perf_counter()
    run = compile_simulate(model, y0, cfg.options)
    compile_s = time.perf_counter() - t0
    log(f"rollout program ready in {compile_s:.1f} s (compiled, or loaded from the "
        f"compile cache); simulating up to {cfg.options.t_max:g} s ...")
    t0 = time.perf_counter()
    res = jax.block_until_ready(run(model, y0, cfg.options))
    wall_s = time.perf_counter() - t0
    from .._studies._report import result_summary

    summary = result_summary(cfg, res)
    summary["wall_s"] = wall_s
    summary["compile_s"] = compile_s
    log(f"done in {wall_s:.2f} s: {summary['outcome']} after {len(summary['steps'])} steps")
    if args.out:
        arrays = {
            k: getattr(res, k)
            for k in (
                "outcome", "reason", "reason_detail", "t_end", "y_end", "n_steps",
                "step_length", "step_period", "step_speed", "step_marks", "section_t",
                "section_y", "section_lead",
            )
        }
        tr = res.trajectory
        count = int(tr.count)
        if cfg.options.n_save > 0:
            arrays.update(
                traj_t=np.asarray(tr.t)[:count], traj_y=np.asarray(tr.y)[:count],
                traj_phase=np.asarray(tr.phase)[:count],
                traj_contact_on=np.asarray(tr.contact_on)[:count],
            )
        _io.write_npz(
            args.out, arrays,
            meta={"kind": "jaxwalk.simulate", "config": cfg.raw, "summary": summary},
        )
        log(f"wrote {args.out}")
    if args.json:
        print(json.dumps(summary))
        return 0
    where = f"   ({cfg.path})" if cfg.path != cfg.walker.name else ""
    print(f"walker: {cfg.walker.name}{where}")
    # the marked events of each step, in seconds after its footfall
    marks = list(summary["steps"][0]["marks"]) if summary["steps"] else []
    heads = ["length (m)", "period (s)", "speed (m/s)"] + [f"{m} (s)" for m in marks]
    width = max(11, *(len(h) for h in heads))
    print(f"{'step':>4}  " + "  ".join(f"{h:>{width}}" for h in heads))
    for k, s in enumerate(summary["steps"], 1):
        cells = [s["length"], s["period"], s["speed"]] + [s["marks"][m] for m in marks]
        print(f"{k:>4}  " + "  ".join(f"{c:{width}.5f}" if c is not None
                                     else f"{'-':>{width}}" for c in cells))
    if marks:
        print(f"(the {', '.join(marks)} column(s): seconds after the step's footfall; "
              "-: not in that step)")
    why = f" ({summary['reason']})" if summary["reason"] != summary["outcome"] else ""
    if summary["reason_detail"]:
        why = f" ({summary['reason']}: {summary['reason_detail']})"
    print(f"outcome: {summary['outcome']}{why} at t = {summary['t_end']:.3f} s")
    if summary["gait"]:
        g = summary["gait"]
        step = "cycle" if summary["per"] == "cycle" else "step"
        print(
            f"gait: {step} length {g['step_length']:.4f} m, {step} period "
            f"{g['step_period']:.4f} s, speed {g['speed']:.4f} m/s"
        )
    return 0


LOADED: dict = {}


def _load(src: str, sets):
    """The config `src` (a path or a bundled name) with `--set` overrides, read and
    checked once per command line: [`precheck`][] reads it before JAX starts,
    the command gets the same object."""
    from .._config import load_config, resolve_path

    key = (resolve_path(src), tuple(sets or ()))
    if key not in LOADED:
        LOADED[key] = load_config(key[0], list(key[1]))
    return LOADED[key]


# The commands that read a cellmap results folder (or its results.npz) as input
FOLDER_INPUTS = ("report", "refine", "plot")


def precheck(args) -> None:
    """Check what can be checked before JAX is imported, so that bad input
    answers at once: the command's numeric options, its config (read and
    checked), and the file it writes (`simulate --out`, `plot --out`); a
    ConfigError or OSError."""
    import math
    import os

    from .._config import ConfigError, bundled_configs

    if args.func is cmd_refine and not 1 <= args.iterations <= 50:
        raise ConfigError(f"--iterations = {args.iterations}: must be in 1..50")
    if args.func is cmd_plot:
        for name in ("fps", "speed"):
            v = getattr(args, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"--{name} {v:g}: must be a number > 0")
    if args.func is cmd_continue and args.method == "arclength":
        from .._studies._checks import check_arclength

        check_arclength(args.step, args.max_points)
    src = getattr(args, "config", None)
    if args.func is cmd_plot:
        src = args.input
        if not (os.path.isfile(src) or os.path.splitext(src)[0] in bundled_configs()):
            return  # the plot command says what it takes
    if src is None:
        return
    if os.path.isdir(src) or src.endswith(".npz"):
        if args.command not in FOLDER_INPUTS:
            raise ConfigError(f"{src}: a folder or result file; `jaxwalk {args.command}` "
                              "reads a config (a .toml file, or a bundled config's name)")
        return  # a results folder or file: its command reads it
    cfg = _load(src, getattr(args, "set", None))
    if args.func is cmd_cellmap:
        from .._config import parse_grid

        parse_grid(cfg)
    if args.command in ("cellmap", "sweep", "continue", "optimize") and not getattr(
            args, "resume", None):
        from .._runs._folder import RunFolder

        # the folder's owner, before JAX (checked again under its lock)
        RunFolder(_default_dir(cfg, args.out), args.command, cfg.raw, {}).check_fresh(
            force=args.force)
    if args.func is cmd_simulate and args.out:
        from .._runs._folder import check_replace

        check_replace(args.out, kind="jaxwalk.simulate", doc=cfg.raw, force=args.force)
        _io.check_writable(args.out)


def _run_config(args, command):
    """(config, results folder or None for the default) of a resumable command:
    from CONFIG, or with `--resume DIR` (and no CONFIG) from the run's record."""
    import os

    from .._config import ConfigError, apply_overrides, config_from_dict
    from .._runs._folder import MANIFEST, read_manifest

    if args.resume:
        if args.out and os.path.abspath(args.out) != os.path.abspath(args.resume):
            raise ConfigError(f"--out {args.out} and --resume {args.resume}: a resumed run "
                              "writes into the folder it resumes; give one of them")
        if args.config is None:
            man = read_manifest(args.resume) if os.path.isdir(args.resume) else None
            if man is None:
                raise ConfigError(f"--resume {args.resume}: not a jaxwalk results folder "
                                  f"(no {MANIFEST})")
            cfg = config_from_dict(apply_overrides(man.get("config") or {}, args.set),
                                   path=os.path.join(args.resume, MANIFEST))
        else:
            cfg = _load(args.config, args.set)
        out = args.resume
    else:
        if args.config is None:
            raise ConfigError(f"jaxwalk {command}: give a CONFIG (or --resume DIR)")
        cfg = _load(args.config, args.set)
        out = None
    return cfg, out


def _open_run(args, command, cfg, out, options, *, key=None, shape=None,
              resumable=True):
    """The RunFolder of this run, checked, locked and its manifest entry written
    (by process 0): `out` None is the default folder, results/CONFIG_NAME."""
    from .._runs import _distributed as dist
    from .._runs._folder import RunFolder

    resume = bool(getattr(args, "resume", None))
    out = out or _default_dir(cfg, getattr(args, "out", None))
    run = RunFolder(out, command, cfg.raw, options, key=key, shape=shape, log=log)
    primary = dist.process_index() == 0
    if resume:
        run.check_resume()  # the folder exists: before the lock goes in
    else:
        run.check_fresh(force=getattr(args, "force", False))
    if primary:
        run.lock()  # then again under the lock: no run may slip in between
        if resume:
            run.check_resume()
        else:
            run.check_fresh(force=getattr(args, "force", False))
    dist.barrier(f"{command}/checked")  # every process checked before the manifest changes
    if not resume:
        run.begin(dist.process_count(), write=primary, record=resumable)
    dist.barrier(f"{command}/begun")
    return run


@contextlib.contextmanager
def _resumable(command, out):
    """On Ctrl-C, say how to carry on with the stopped run."""
    try:
        yield
    except KeyboardInterrupt:
        log(f"the run in {out} stopped; carry on with: jaxwalk {command} --resume {out}")
        raise


def cmd_cellmap(args) -> int:
    import os

    from .._runs import _distributed as dist
    from .._studies._cellmap import cellmap, parse_grid
    from .._studies._mapfiles import RESULTS_NPZ, SUMMARY_JSON, read_result_files
    from .._studies._progress import stderr_progress

    cfg, out = _run_config(args, "cellmap")
    axes = parse_grid(cfg)  # grid errors before any work
    if args.format == "netcdf":
        from .._studies._mapfiles import netcdf_available

        missing = netcdf_available()
        if missing:
            from .._config import ConfigError

            raise ConfigError(f"--format netcdf: needs xarray and h5netcdf: {missing}")
    shape = [len(a.values) for a in axes]
    n_cells = int(np.prod(shape))
    if not args.resume:
        from .._studies._cellgrid import check_memory

        check_memory(cfg.model(), cfg.options, n_cells, cfg.walker.n_q)  # before the folder
    run = _open_run(args, "cellmap", cfg, out, {"first": bool(args.first)}, shape=shape)
    out = run.folder
    me, procs = dist.process_index(), dist.process_count()
    if run.manifest.get("status") == "complete":
        summary = read_result_files(out)[2]
        log(f"{out}: the run is complete; nothing to resume")
        if me == 0:
            print_cellmap(summary, args.json)
        return 0
    log(f"{cfg.walker.name}: cell map of {n_cells} cells over "
        + " x ".join(f"{a.name}[{len(a.values)}]" for a in axes)
        + (" (stopping at the first gait)" if args.first else "")
        + (f" on {procs} processes (this is process {me})" if procs > 1 else ""))
    with _resumable("cellmap", out):
        res = cellmap(cfg, first=args.first,
                      progress=(stderr_progress(n_cells, float(cfg.options.t_max))
                                if me == 0 else None),
                      run=run, resume=bool(args.resume), log=log)
    summary = res.summary()
    if me != 0:
        log(f"process {me}: done; process 0 writes the results")
        return 0
    res.save(out)
    files = [os.path.join(out, RESULTS_NPZ), os.path.join(out, SUMMARY_JSON)]
    log(f"wrote {files[0]} and {files[1]} "
        f"(the map: {res.wall_s:.1f} s rolling out, {res.compile_s:.1f} s compiling its "
        "rollout programs)")
    if args.format == "netcdf":
        res.save_netcdf(os.path.join(out, "results.nc"))
        files.append(os.path.join(out, "results.nc"))
        log(f"wrote {out}/results.nc")
    if not args.no_plot:
        from .. import plots

        for by in ("outcome", "gait"):
            plots.cellmap_image(res, os.path.join(out, f"cellmap_{by}.png"), by=by)
            files.append(os.path.join(out, f"cellmap_{by}.png"))
        log(f"wrote {out}/cellmap_outcome.png and {out}/cellmap_gait.png")
    run.complete(files)
    print_cellmap(summary, args.json)
    return 0


PLOT_KINDS = {
    "stick": "stick figure of the last gait cycle (.png)",
    "animate": "animation of the rollout (.gif, or .mp4 with ffmpeg)",
    "history": "angles and foot forces over the gait cycle (.png)",
    "cellmap": "cell-map slices by outcome (--by gait: by gait) (.png)",
    "convergence": "average speed per step of every cell that walked (.png)",
    "energy": "cumulative energy loss by source within one step (.png)",
}
GAIT_PLOTS = ("stick", "animate", "history")  # and energy: from a config


def cmd_plot(args) -> int:
    import os

    from .. import plots
    from .._config import ConfigError

    kind = args.kind
    if kind not in PLOT_KINDS:
        raise ConfigError(f"plot kind {kind!r}: unknown; allowed: {', '.join(PLOT_KINDS)}")
    ext = ".gif" if kind == "animate" else ".png"
    src = args.input
    # the input before the output folder is made (nothing made for a bad input)
    if not os.path.exists(src):
        if kind in GAIT_PLOTS or kind == "energy":
            from .._config import resolve_path

            resolve_path(src)  # a bundled config's name, or the error naming them
        else:
            raise ConfigError(f"{src}: no such file or folder; a {kind} plot reads the "
                              "results folder of `jaxwalk cellmap` (or its results.npz)")
    if args.out:
        out = args.out
    elif os.path.isdir(src):
        out = os.path.join(src, f"{kind}{ext}")
    else:
        stem = os.path.splitext(os.path.basename(src))[0] or kind
        folder = os.path.dirname(src) if src.endswith(".npz") else os.path.join("results", stem)
        out = os.path.join(folder or ".", f"{kind}{ext}")

    # before any work: a default folder is made, a given one must exist
    from .._runs._folder import check_replace

    formats = (".gif", ".mp4") if kind == "animate" else (".png", ".pdf", ".svg")
    _io.check_output_path(out)
    if not os.path.isdir(out) and not out.lower().endswith(formats):
        raise ConfigError(f"--out {out}: the {kind} plot is written as "
                          f"{', '.join(formats)}; give a file name ending in one of them")
    check_replace(out, kind="", suffixes=(".png", ".pdf", ".svg", ".gif", ".mp4"),
                  force=args.force)
    _io.check_writable(out, create_folder=not args.out)
    try:
        if kind == "energy":
            if src.endswith(".npz") or os.path.isdir(src):
                raise ConfigError(f"{src}: the energy plot needs a config (its gait is "
                                  "walked to and one step accounted)")

            from .._studies._report import step_energy_breakdown
            from ..plots._common import _title as figure_title

            cfg = _load(src, args.set)
            log(f"{cfg.walker.name}: walking to the gait, then one step with energy "
                "accounting ...")
            breakdown, rep = step_energy_breakdown(cfg)
            plots.energy(breakdown, out, title=figure_title(
                cfg, f"energy loss by source over one step ({rep['step_period']:.3f} s)"))
        elif kind in GAIT_PLOTS:
            if args.by is not None:
                raise ConfigError(f"--by: only for the cellmap plot, not {kind}")
            rec = plots.load_gait(src, args.set, progress=log)
            if kind == "stick":
                plots.stick(rec, out)
            elif kind == "history":
                plots.history(rec, out)
            else:
                _, frames = plots.animate(rec, out, fps=args.fps, speed=args.speed)
                log(f"{frames} frames")
        else:
            if args.set:
                raise ConfigError(f"--set: a {kind} plot reads a saved result, not a config")
            data = plots.load_cellmap(src)
            if kind == "cellmap":
                plots.cellmap_image(data, out, by=args.by or "outcome")
            else:
                plots.convergence(data, out)
    except plots.PlotError as e:
        raise ConfigError(str(e)) from None
    log(f"wrote {out}")
    return 0


def cmd_report(args) -> int:
    import os

    from .._config import ConfigError
    from .._studies._report import cellmap_report, config_report, format_report

    src = args.config
    if os.path.isdir(src) or src.endswith(".npz"):
        from .._studies._mapfiles import load_result

        cfg, _, summary = load_result(src, args.set)
        gaits = summary["gaits"]
        if not gaits:
            raise ConfigError(f"{src}: the cell map found no periodic gait")
        log(f"{cfg.walker.name}: energy of one step of each of {len(gaits)} gaits ...")
        reports = cellmap_report(cfg, gaits)
    else:
        cfg = _load(src, args.set)
        log(f"{cfg.walker.name}: walking to the gait, then one step with energy "
            "accounting ...")
        reports = config_report(cfg)
    if args.json:
        print(_io.json_text({"gaits": reports}))
    else:
        print(format_report(reports))
    return 0


def cmd_refine(args) -> int:
    import os

    from .._config import ConfigError
    from .._studies._floquet import stability_verdict
    from .._studies._stepmap import (
        cellmap_fixed_points,
        config_fixed_point,
        no_fixed_point,
    )

    if not 1 <= args.iterations <= 50:
        raise ConfigError(f"--iterations = {args.iterations}: must be in 1..50")
    src = args.config
    if os.path.isdir(src) or src.endswith(".npz"):
        from .._studies._mapfiles import load_result

        cfg, arrays, _ = load_result(src, args.set)
        log(f"{cfg.walker.name}: Newton on the step map from one cell of each gait of "
            "the map (derivatives by forward-mode autodiff) ...")
        r = cellmap_fixed_points(cfg, arrays, iterations=args.iterations, progress=log)
        for f in r["failed"]:
            log(no_fixed_point(cfg, f"{src}: gait {f['gait_id']} ({f['cells']} cells)",
                               f["residual"], r["tol"],
                               args.iterations if f["newton"] == "max_steps" else None,
                               f["newton"]))
        if args.json:
            print(_io.json_text(r))
        else:
            print(f"walker: {r['walker']}   {r['candidates']} candidate cell(s) refined, "
                  f"{r['converged']} gait(s) converged to |P(u) - u| < {r['tol']:g}, "
                  f"{len(r['gaits'])} distinct fixed point(s), {len(r['failed'])} "
                  "gait(s) without one")
            step = "cycle" if r["per"] == "cycle" else "step"
            for k, g in enumerate(r["gaits"]):
                print(f"fixed point {k}: {g['cells']} cells, residual "
                      f"{g['residual']:.1e}; {step} {g['step_length']:.6f} m in "
                      f"{g['step_period']:.6f} s, speed {g['speed']:.6f} m/s")
                print_multipliers(g)
        return 1 if r["failed"] else 0
    cfg = _load(src, args.set)
    log(f"{cfg.walker.name}: walking to the gait, then Newton on the step map "
        "(derivatives by forward-mode autodiff) ...")
    r = config_fixed_point(cfg, iterations=args.iterations, progress=log)
    if not r["converged"]:
        log(no_fixed_point(cfg, cfg.path, r["residual"][-1], r["tol"],
                           len(r["residual"]) - 1, r["newton"]))
    if args.json:
        print(_io.json_text(r))
        return 0 if r["converged"] else 1
    cycle = r["per"] == "cycle"
    what = "stride" if cycle else "step"
    print(f"walker: {r['walker']}   " + (
        f"fixed point of the {what} map (left footfall)" if r["converged"] else
        f"NO fixed point of the {what} map: Newton did not converge"))
    chord = [str(i + 1) for i, kind in enumerate(r["passes"]) if kind == "chord"]
    reused = (f"; number {', '.join(chord)} by a chord pass: the Jacobian of the "
              "Newton pass before reused" if chord else "")
    print("Newton |P(u) - u|: " + ", ".join(f"{v:.2e}" for v in r["residual"]) +
          f"   (converged where below {r['tol']:g}{reused})")
    step = "cycle" if cycle else "step"
    if r["converged"]:
        print(f"gait: {step} length {r['step_length']:.6f} m, {step} period "
              f"{r['step_period']:.6f} s, speed {r['speed']:.6f} m/s")
        print_multipliers(r)
    else:
        print(f"  stability: {stability_verdict(r['moduli'], False)}")
    print(f"  the rollout's periodicity test had std {r['periodicity_std']:.1e} m/s")
    return 0 if r["converged"] else 1


def cmd_robustness(args) -> int:
    from .._studies._robustness import robustness

    cfg = _load(args.config, args.set)
    log(f"{cfg.walker.name}: walking to the gait, then bisecting step heights ...")
    r = robustness(cfg, resolution=args.resolution, per_round=args.per_round,
                   steps_after=args.steps_after, progress=log, block=args.block)
    if args.json:
        print(_io.json_text(r))
        return 0
    leg = r["leg_length"]
    x0, x1 = (x - r["foot_x"] for x in r["block_span"])
    where = (f"a stone from {x0:.4f} to {x1:.4f} m ahead of the foot that landed (one "
             "footfall on it)" if r["block"] == "stone" else
             f"a plateau from {x0:.4f} m ahead of the foot that landed")
    print(f"walker: {cfg.walker.name}   leg length {leg:.4f} m   resolution "
          f"{r['resolution']:g} m   survival: {r['steps_after']} steps after the block")
    print(f"block: {where}")
    print(f"largest step-up:   {r['step_up']:+.4f} m ({100 * r['step_up_fraction']:.2f} % "
          "of the leg)")
    print(f"deepest step-down: {r['step_down']:+.4f} m ({100 * r['step_down_fraction']:.2f} % "
          "of the leg)")
    return 0


def _read_json(path: str):
    """The JSON document in `path`; a ConfigError naming the file when it is
    missing or not JSON."""
    from .._config import ConfigError

    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: unreadable ({_io.short(str(e), 120)})") from None


def _default_dir(cfg, out) -> str:
    """The results folder: `out`, or by default results/CONFIG_NAME."""
    import os

    return out or os.path.join(
        "results", os.path.splitext(os.path.basename(cfg.path))[0] or "results")


def cmd_continue(args) -> int:
    import os

    from .._config import ConfigError
    from .._studies._continuation import (
        arclength_continuation,
        parameter_target,
        study_continuation,
    )

    cfg = _load(args.config, args.set)
    target = parameter_target(cfg, args.param, args.to)  # bad input before any work
    key = f"continue_{args.method}_{target.key}"
    options = {"param": args.param, "to": args.to, "method": args.method}
    if args.from_state and args.method != "arclength":
        raise ConfigError("--from-state: only with --method arclength")
    if args.from_state:
        from .._studies._section import check_full_state

        check_full_state(cfg, "--from-state")  # before the results folder
    options.update({"step": args.step, "max_points": args.max_points,
                    "from_state": args.from_state}
                   if args.method == "arclength" else {"sensitivity": args.sensitivity})
    run = _open_run(args, "continue", cfg, None, options, key=key, resumable=False)
    out = run.folder
    start = ("from the config's state" if args.from_state
             else "walking to the gait, then")
    log(f"{cfg.walker.name}: {start} continuing {target.name} from "
        f"{target.start:g} to {target.to:g} ({args.method}) ...")
    if args.method == "study":
        r = study_continuation(cfg, args.param, args.to,
                               sensitivity_value=args.sensitivity, progress=log)
    else:
        r = arclength_continuation(cfg, args.param, args.to, ds=args.step,
                                   max_points=args.max_points, progress=log,
                                   from_state=args.from_state)
    stem = os.path.join(out, key)
    from .. import plots

    files = r.save(stem)
    plots.branch(r, stem + ".png")
    run.complete([*files, stem + ".png"])
    log(f"wrote {stem}.csv, {stem}.json and {stem}.png")
    if args.json:
        print(_io.json_text(r))
        return 0
    print_branch(r)
    return 0


def cmd_optimize(args) -> int:
    import os

    from .._studies._design import design_problem, gradient_design, nelder_mead

    cfg = _load(args.config, args.set)
    prob = design_problem(cfg)  # bad input before any work
    folder = _open_run(args, "optimize", cfg, None, {"method": args.method},
                       key=f"optimize_{args.method.replace('-', '_')}", resumable=False)
    out, files = folder.folder, []
    methods = ("nelder-mead", "gradient") if args.method == "both" else (args.method,)
    results = {}
    for method in methods:
        log(f"{cfg.walker.name}: {method} over " + ", ".join(
            f"{n} in [{a:g}, {b:g}]" for n, a, b in zip(prob.names, prob.lo, prob.hi))
            + f"; target step {prob.step_length:g} m in {prob.step_period:g} s ...")
        run = nelder_mead if method == "nelder-mead" else gradient_design
        results[method] = r = run(cfg, prob, progress=log)
        stem = os.path.join(out, f"optimize_{method.replace('-', '_')}")
        files += r.save(stem)
        log(f"wrote {stem}.csv and {stem}.json")
        _io.check_interrupt()
    folder.complete(files)
    if args.json:
        print(_io.json_text(results if len(results) > 1 else results[methods[0]]))
        return 0
    for method, r in results.items():
        print(f"{method}: {r['evaluations']} evaluations, {r['rollouts']} rollouts, "
              f"{r['wall_s']:.1f} s")
        for k, p in enumerate(r["path"]):
            gait = ("no gait" if p["step_length"] is None else
                    f"step {p['step_length']:.5f} m in {p['step_period']:.5f} s")
            print(f"  {k:>3}  f = {p['objective']:<12.6g} " + ", ".join(
                f"{n} = {v:.6g}" for n, v in p["x"].items()) + f"   {gait}"
                f"   (after {p['evaluations']} evaluations)")
        best = r["optimum"]
        print("  optimum: f = {:.6g} at {}".format(best["objective"], ", ".join(
            f"{n} = {v:.6g}" for n, v in best["x"].items()))
            + ("" if "stable" not in r else
               f"; gait {'stable' if r['stable'] else 'unstable'} (Floquet multipliers)"))
    return 0


def cmd_sweep(args) -> int:
    import os

    from .._runs import _distributed as dist
    from .._studies._sweep import sweep, sweep_points

    cfg, out = _run_config(args, "sweep")
    name, values, start, _ = sweep_points(cfg)  # bad input before any work
    key = f"sweep_{name.rpartition('.')[2]}"
    run = _open_run(args, "sweep", cfg, out, {}, key=key)
    out = run.folder
    me, procs = dist.process_index(), dist.process_count()
    stem = os.path.join(out, key)
    if run.manifest.get("status") == "complete":
        r = _read_json(stem + ".json")
        log(f"{out}: the run is complete; nothing to resume")
    else:
        origin = {"nearest": "the gait of the nearest value solved", "previous":
                  "the previous value's gait", "config": "the config's initial state"}
        log(f"{cfg.walker.name}: sweep of {name} over {len(values)} values (each from "
            f"{origin[start]})" + (f" on {procs} processes (this is process {me})"
                                   if procs > 1 else "") + " ...")
        with _resumable("sweep", out):
            r = sweep(cfg, progress=log, run=run, resume=bool(args.resume))
        if me != 0:
            log(f"process {me}: done; process 0 writes the results")
            return 0
        from .. import plots

        files = r.save(stem)
        plots.sweep(r, stem + ".png")
        run.complete([*files, stem + ".png"])
        log(f"wrote {stem}.csv, {stem}.json and {stem}.png")
    if me != 0:
        return 0
    if args.json:
        print(_io.json_text(r))
    else:
        print_sweep(r, cfg, name)
    return 0


def cmd_keys(args) -> int:
    from .._config import describe_keys

    print(describe_keys(args.walker))
    return 0
