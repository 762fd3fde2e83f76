"""The `jaxwalk` command line.

    jaxwalk simulate CONFIG [--set section.key=value ...] [--json] [--out FILE.npz]
    jaxwalk cellmap CONFIG [--set section.key=value ...] [--json] [--out DIR] [--first]
                   [--format npz|netcdf]
                   [--resume DIR] [--coordinator HOST:PORT --num-processes N --process-id I]
    jaxwalk plot KIND INPUT [--out FILE] [--set section.key=value ...]
    jaxwalk report INPUT [--set section.key=value ...] [--json]
    jaxwalk robustness CONFIG [--set section.key=value ...] [--json] [--resolution M]
                       [--block stone|plateau]
    jaxwalk refine INPUT [--set section.key=value ...] [--json] [--iterations N]
    jaxwalk continue CONFIG --param NAME --to VALUE [--method arclength|study] [--json]
    jaxwalk optimize CONFIG [--method nelder-mead|gradient|both] [--json] [--out DIR]
    jaxwalk sweep CONFIG [--set section.key=value ...] [--json] [--out DIR] [--resume DIR]
                 [--coordinator HOST:PORT --num-processes N --process-id I]
    jaxwalk keys WALKER

Results go to stdout (a table, or one JSON object with `--json`); logs and progress
go to stderr. Bad input exits with status 2 and one line saying what was wrong.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time

import numpy as np

EXIT_USAGE = 2


def _log(msg: str) -> None:
    print(f"jaxwalk: {msg}", file=sys.stderr, flush=True)


def cmd_simulate(args) -> int:
    import jax
    import numpy as np

    from . import _io
    from ._sim._rollout import compile_simulate

    cfg = _load(args.config, args.set)
    if args.out:
        _io.check_writable(args.out)
    model = cfg.model()
    y0 = cfg.initial_state()
    _log(f"{cfg.walker.name}: compiling the rollout ...")
    t0 = time.perf_counter()
    run = compile_simulate(model, y0, cfg.options)
    compile_s = time.perf_counter() - t0
    _log(f"rollout program ready in {compile_s:.1f} s (compiled, or loaded from the "
         f"compile cache); simulating up to {cfg.options.t_max:g} s ...")
    t0 = time.perf_counter()
    res = jax.block_until_ready(run(model, y0, cfg.options))
    wall_s = time.perf_counter() - t0
    from ._studies._report import result_summary

    summary = result_summary(cfg, res)
    summary["wall_s"] = wall_s
    summary["compile_s"] = compile_s
    _log(f"done in {wall_s:.2f} s: {summary['outcome']} after {len(summary['steps'])} steps")
    if args.out:
        arrays = {
            k: getattr(res, k)
            for k in (
                "outcome", "reason", "t_end", "y_end", "n_steps", "step_length",
                "step_period", "step_speed", "section_t", "section_y", "section_lead",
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
        _log(f"wrote {args.out}")
    if args.json:
        print(json.dumps(summary))
        return 0
    where = f"   ({cfg.path})" if cfg.path != cfg.walker.name else ""
    print(f"walker: {cfg.walker.name}{where}")
    print(f"{'step':>4}  {'length (m)':>11}  {'period (s)':>11}  {'speed (m/s)':>11}")
    for k, s in enumerate(summary["steps"], 1):
        cells = [s["length"], s["period"], s["speed"]]
        print(f"{k:>4}  " + "  ".join(f"{c:11.5f}" if c is not None else f"{'nan':>11}"
                                     for c in cells))
    why = f" ({summary['reason']})" if summary["reason"] != summary["outcome"] else ""
    print(f"outcome: {summary['outcome']}{why} at t = {summary['t_end']:.3f} s")
    if summary["gait"]:
        g = summary["gait"]
        step = "cycle" if summary["per"] == "cycle" else "step"
        print(
            f"gait: {step} length {g['step_length']:.4f} m, {step} period "
            f"{g['step_period']:.4f} s, speed {g['speed']:.4f} m/s"
        )
    return 0


_LOADED: dict = {}


def _load(src: str, sets):
    """The config `src` (a path or a bundled name) with `--set` overrides, read and
    checked once per command line: [`_precheck`][] reads it before JAX starts,
    the command gets the same object."""
    from ._config import load_config, resolve_path

    key = (resolve_path(src), tuple(sets or ()))
    if key not in _LOADED:
        _LOADED[key] = load_config(key[0], list(key[1]))
    return _LOADED[key]


def _precheck(args) -> None:
    """Read and check the command's config (and `simulate --out`) before JAX is
    imported, so that a bad one answers at once: a ConfigError or OSError."""
    import os

    from ._config import bundled_configs

    src = getattr(args, "config", None)
    if args.func is cmd_plot:
        src = args.input
        if not (os.path.isfile(src) or os.path.splitext(src)[0] in bundled_configs()):
            return  # the plot command says what it takes
    if src is None or os.path.isdir(src) or src.endswith(".npz"):
        return  # a results folder or file: its command reads it
    cfg = _load(src, getattr(args, "set", None))
    if args.func is cmd_cellmap:
        from ._config import parse_grid

        parse_grid(cfg)
    if args.func is cmd_simulate and args.out:
        from . import _io

        _io.check_writable(args.out)


def _run_config(args, command):
    """(config, results folder or None for the default) of a resumable command:
    from CONFIG, or with `--resume DIR` (and no CONFIG) from the run's record."""
    import os

    from ._config import ConfigError, apply_overrides, config_from_dict
    from ._runs._folder import MANIFEST, read_manifest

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


def _open_run(args, command, cfg, out, options):
    """The checked RunFolder of this run, its manifest written (by process 0)."""
    from ._runs import _distributed as dist
    from ._runs._folder import RunFolder

    run = RunFolder(out, command, cfg.raw, options)
    if args.resume:
        run.check_resume()
    else:
        run.check_fresh()
    dist.barrier(f"{command}/checked")  # every process checked before the manifest changes
    if not args.resume:
        run.begin(dist.process_count(), write=dist.process_index() == 0)
    dist.barrier(f"{command}/begun")
    return run


@contextlib.contextmanager
def _resumable(command, out):
    """On Ctrl-C, say how to carry on with the stopped run."""
    try:
        yield
    except KeyboardInterrupt:
        _log(f"the run in {out} stopped; carry on with: jaxwalk {command} --resume {out}")
        raise


def _print_cellmap(summary, as_json) -> None:
    if as_json:
        print(json.dumps(summary))
        return
    print(f"walker: {summary['walker']}   cells: {summary['cells']}   "
          + ", ".join(f"{k} {v}" for k, v in summary["outcomes"].items()))
    if not summary["gaits"]:
        print("no stable periodic gait found")
    step = "cycle" if summary.get("per") == "cycle" else "step"
    for k, g in enumerate(summary["gaits"]):
        print(f"gait {k}: speed {g['speed']:.4f} m/s, {step} length {g['step_length']:.4f} m, "
              f"{step} period {g['step_period']:.4f} s, {g['cells']} cells")


def cmd_cellmap(args) -> int:
    import os

    from ._runs import _distributed as dist
    from ._studies._cellmap import (
        RESULTS_NPZ,
        SUMMARY_JSON,
        cellmap,
        parse_grid,
        read_result_files,
        stderr_progress,
    )

    cfg, out = _run_config(args, "cellmap")
    axes = parse_grid(cfg)  # grid errors before any work
    if args.format == "netcdf":
        from ._studies._cellmap import netcdf_available

        missing = netcdf_available()
        if missing:
            from ._config import ConfigError

            raise ConfigError(f"--format netcdf: needs xarray and h5netcdf: {missing}")
    n_cells = int(np.prod([len(a.values) for a in axes]))
    out = out or _results_dir(cfg, args.out)
    run = _open_run(args, "cellmap", cfg, out, {"first": bool(args.first)})
    me, procs = dist.process_index(), dist.process_count()
    if run.manifest.get("status") == "complete":
        summary = read_result_files(out)[2]
        _log(f"{out}: the run is complete; nothing to resume")
        if me == 0:
            _print_cellmap(summary, args.json)
        return 0
    _log(f"{cfg.walker.name}: cell map of {n_cells} cells over "
         + " x ".join(f"{a.name}[{len(a.values)}]" for a in axes)
         + (" (stopping at the first gait)" if args.first else "")
         + (f" on {procs} processes (this is process {me})" if procs > 1 else ""))
    with _resumable("cellmap", out):
        res = cellmap(cfg, first=args.first,
                      progress=(stderr_progress(n_cells, float(cfg.options.t_max))
                                if me == 0 else None),
                      run=run, resume=bool(args.resume), log=_log)
    summary = res.summary()
    if me != 0:
        _log(f"process {me}: done; process 0 writes the results")
        return 0
    res.save(out)
    files = [os.path.join(out, RESULTS_NPZ), os.path.join(out, SUMMARY_JSON)]
    _log(f"wrote {files[0]} and {files[1]} "
         f"({res.wall_s:.1f} s run, {res.compile_s:.1f} s compile)")
    if args.format == "netcdf":
        res.save_netcdf(os.path.join(out, "results.nc"))
        files.append(os.path.join(out, "results.nc"))
        _log(f"wrote {out}/results.nc")
    if not args.no_plot:
        from . import plots

        for by in ("outcome", "gait"):
            plots.cellmap_image(res, os.path.join(out, f"cellmap_{by}.png"), by=by)
            files.append(os.path.join(out, f"cellmap_{by}.png"))
        _log(f"wrote {out}/cellmap_outcome.png and {out}/cellmap_gait.png")
    run.complete(files)
    _print_cellmap(summary, args.json)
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

    from . import plots
    from ._config import ConfigError

    kind = args.kind
    if kind not in PLOT_KINDS:
        raise ConfigError(f"plot kind {kind!r}: unknown; allowed: {', '.join(PLOT_KINDS)}")
    ext = ".gif" if kind == "animate" else ".png"
    src = args.input
    if args.out:
        out = args.out
    elif os.path.isdir(src):
        out = os.path.join(src, f"{kind}{ext}")
    else:
        stem = os.path.splitext(os.path.basename(src))[0] or kind
        folder = os.path.dirname(src) if src.endswith(".npz") else os.path.join("results", stem)
        out = os.path.join(folder or ".", f"{kind}{ext}")
    from . import _io

    # before any work: a default folder is made, a given one must exist
    _io.check_writable(out, create_folder=not args.out)
    try:
        if kind == "energy":
            if src.endswith(".npz") or os.path.isdir(src):
                raise ConfigError(f"{src}: the energy plot needs a config (its gait is "
                                  "walked to and one step accounted)")

            cfg = _load(src, args.set)
            _log(f"{cfg.walker.name}: walking to the gait, then one step with energy "
                 "accounting ...")
            breakdown, rep = plots.step_energy_breakdown(cfg)
            plots.energy(breakdown, out, title=plots._title(
                cfg, f"energy loss by source over one step ({rep['step_period']:.3f} s)"))
        elif kind in GAIT_PLOTS:
            if args.by is not None:
                raise ConfigError(f"--by: only for the cellmap plot, not {kind}")
            rec = plots.load_gait(src, args.set, progress=_log)
            if kind == "stick":
                plots.stick(rec, out)
            elif kind == "history":
                plots.history(rec, out)
            else:
                _, frames = plots.animate(rec, out, fps=args.fps, speed=args.speed)
                _log(f"{frames} frames")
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
    _log(f"wrote {out}")
    return 0


def cmd_report(args) -> int:
    import os

    from ._config import ConfigError
    from ._studies._report import cellmap_report, config_report, format_report

    src = args.config
    if os.path.isdir(src) or src.endswith(".npz"):
        from ._studies._cellmap import load_result

        cfg, _, summary = load_result(src, args.set)
        gaits = summary["gaits"]
        if not gaits:
            raise ConfigError(f"{src}: the cell map found no periodic gait")
        _log(f"{cfg.walker.name}: energy of one step of each of {len(gaits)} gaits ...")
        reports = cellmap_report(cfg, gaits)
    else:
        cfg = _load(src, args.set)
        _log(f"{cfg.walker.name}: walking to the gait, then one step with energy "
             "accounting ...")
        reports = config_report(cfg)
    if args.json:
        print(json.dumps({"gaits": reports}))
    else:
        print(format_report(reports))
    return 0


def _print_multipliers(r):
    print("  Floquet multipliers (modulus): " + ", ".join(
        f"{complex(*z):.4g} ({m:.3g})" for z, m in zip(r["multipliers"], r["moduli"])))
    print(f"  stable: {'yes' if r['stable'] else 'no'} (all multipliers but the flow's "
          "inside the unit circle)")


def cmd_refine(args) -> int:
    import os

    from ._config import ConfigError
    from ._studies._stepmap import cellmap_fixed_points, config_fixed_point

    if not 1 <= args.iterations <= 50:
        raise ConfigError(f"--iterations = {args.iterations}: must be in 1..50")
    src = args.config
    if os.path.isdir(src) or src.endswith(".npz"):
        from ._studies._cellmap import load_result

        cfg, arrays, _ = load_result(src, args.set)
        _log(f"{cfg.walker.name}: Newton on the step map from every periodic cell at "
             "once (derivatives by forward-mode autodiff) ...")
        r = cellmap_fixed_points(cfg, arrays, iterations=args.iterations, progress=_log)
        if args.json:
            print(json.dumps(r))
            return 0
        print(f"walker: {r['walker']}   {r['candidates']} periodic cells refined, "
              f"{r['converged']} converged, {len(r['gaits'])} distinct fixed points")
        step = "cycle" if r["per"] == "cycle" else "step"
        for k, g in enumerate(r["gaits"]):
            print(f"gait {k}: {g['cells']} cells, residual {g['residual']:.1e}; {step} "
                  f"{g['step_length']:.6f} m in {g['step_period']:.6f} s, speed "
                  f"{g['speed']:.6f} m/s")
            _print_multipliers(g)
        return 0
    cfg = _load(src, args.set)
    _log(f"{cfg.walker.name}: walking to the gait, then Newton on the step map "
         "(derivatives by forward-mode autodiff) ...")
    r = config_fixed_point(cfg, iterations=args.iterations, progress=_log)
    if args.json:
        print(json.dumps(r))
        return 0
    cycle = r["per"] == "cycle"
    print(f"walker: {r['walker']}   fixed point of the {'stride' if cycle else 'step'} "
          "map (left footfall)")
    print("Newton |P(u) - u|: " + ", ".join(f"{v:.2e}" for v in r["residual"]))
    step = "cycle" if cycle else "step"
    print(f"gait: {step} length {r['step_length']:.6f} m, {step} period "
          f"{r['step_period']:.6f} s, speed {r['speed']:.6f} m/s")
    _print_multipliers(r)
    print(f"  the rollout's periodicity test had std {r['periodicity_std']:.1e} m/s")
    return 0


def cmd_robustness(args) -> int:
    from ._studies._robustness import robustness

    cfg = _load(args.config, args.set)
    _log(f"{cfg.walker.name}: walking to the gait, then bisecting step heights ...")
    r = robustness(cfg, resolution=args.resolution, per_round=args.per_round,
                   steps_after=args.steps_after, progress=_log, block=args.block)
    if args.json:
        print(json.dumps(r))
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


def _results_dir(cfg, out) -> str:
    """The results folder (default results/CONFIG_NAME), created and writable."""
    import os

    out = out or os.path.join(
        "results", os.path.splitext(os.path.basename(cfg.path))[0] or "results")
    from . import _io

    _io.make_folder(out, f"output folder {out!r} cannot be created or written")
    return out


def cmd_continue(args) -> int:
    import os

    from ._studies._continuation import (
        arclength_continuation,
        parameter_target,
        save_branch,
        study_continuation,
    )

    cfg = _load(args.config, args.set)
    target = parameter_target(cfg, args.param, args.to)  # bad input before any work
    out = _results_dir(cfg, args.out)
    _log(f"{cfg.walker.name}: walking to the gait, then continuing {target.name} from "
         f"{target.start:g} to {target.to:g} ({args.method}) ...")
    if args.method == "study":
        r = study_continuation(cfg, args.param, args.to,
                               sensitivity_value=args.sensitivity, progress=_log)
    else:
        r = arclength_continuation(cfg, args.param, args.to, ds=args.step,
                                   max_points=args.max_points, progress=_log)
    stem = os.path.join(out, f"continue_{args.method}_{target.key}")
    from . import plots

    save_branch(r, stem)
    plots.branch(r, stem + ".png")
    _log(f"wrote {stem}.csv, {stem}.json and {stem}.png")
    if args.json:
        print(json.dumps(r))
        return 0
    print_branch(r)
    return 0


def print_branch(r: dict) -> None:
    """The table of a continuation result (see `jaxwalk continue`)."""
    from ._studies._continuation import branch_table

    name = r["param"]
    print(f"walker: {r['walker']}   {name}: {r['start']:g} -> {r['to']:g}   "
          f"method: {r['method']}")
    print(f"{'#':>3} {name:>18} {'speed':>9} {'length':>9} {'period':>9} "
          f"{'max|m|':>7}  note")

    def num(x, f=".5f"):
        return format(x, f) if x is not None else "-"

    for k, (lam, v, sl, per, mm, stable, event) in enumerate(branch_table(r)):
        note = event or ("" if stable else "unstable" if mm is not None else "no gait")
        print(f"{k + 1:>3} {lam:>18.6g} {num(v):>9} {num(sl):>9} {num(per):>9} "
              f"{num(mm, '.3f'):>7}  {note}")
    if r["method"] == "study":
        print("reached the target" if r["reached"] else
              f"no stable periodic gait at {name} = {r['failed_at']:g}: the target is "
              "declared to have none")
    else:
        print(f"branch: {r['end']}" + "".join(
            f"; {e['kind']} at {e['param']:.6g}" for e in r["events"]))


def cmd_optimize(args) -> int:
    import os

    from . import _io
    from ._studies._design import (
        design_problem,
        gradient_design,
        nelder_mead,
        save_design,
    )

    cfg = _load(args.config, args.set)
    prob = design_problem(cfg)  # bad input before any work
    out = _results_dir(cfg, args.out)
    methods = ("nelder-mead", "gradient") if args.method == "both" else (args.method,)
    results = {}
    for method in methods:
        _log(f"{cfg.walker.name}: {method} over " + ", ".join(
            f"{n} in [{a:g}, {b:g}]" for n, a, b in zip(prob.names, prob.lo, prob.hi))
            + f"; target step {prob.step_length:g} m in {prob.step_period:g} s ...")
        run = nelder_mead if method == "nelder-mead" else gradient_design
        results[method] = r = run(cfg, prob, progress=_log)
        stem = os.path.join(out, f"optimize_{method.replace('-', '_')}")
        save_design(r, stem)
        _log(f"wrote {stem}.csv and {stem}.json")
        _io.check_interrupt()
    if args.json:
        print(json.dumps(results if len(results) > 1 else results[methods[0]]))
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

    from ._runs import _distributed as dist
    from ._studies._sweep import save_sweep, sweep, sweep_points

    cfg, out = _run_config(args, "sweep")
    name, values, start, _ = sweep_points(cfg)  # bad input before any work
    out = out or _results_dir(cfg, args.out)
    run = _open_run(args, "sweep", cfg, out, {})
    me, procs = dist.process_index(), dist.process_count()
    stem = os.path.join(out, f"sweep_{name.rpartition('.')[2]}")
    if run.manifest.get("status") == "complete":
        with open(stem + ".json") as f:
            r = json.load(f)
        _log(f"{out}: the run is complete; nothing to resume")
    else:
        origin = {"nearest": "the gait of the nearest value solved", "previous":
                  "the previous value's gait", "config": "the config's initial state"}
        _log(f"{cfg.walker.name}: sweep of {name} over {len(values)} values (each from "
             f"{origin[start]})" + (f" on {procs} processes (this is process {me})"
                                   if procs > 1 else "") + " ...")
        with _resumable("sweep", out):
            r = sweep(cfg, progress=_log, run=run, resume=bool(args.resume))
        if me != 0:
            _log(f"process {me}: done; process 0 writes the results")
            return 0
        from . import plots

        files = save_sweep(r, stem)
        plots.sweep(r, stem + ".png")
        run.complete([*files, stem + ".png"])
        _log(f"wrote {stem}.csv, {stem}.json and {stem}.png")
    if me != 0:
        return 0
    if args.json:
        print(json.dumps(r))
    else:
        _print_sweep(r, cfg, name)
    return 0


def _print_sweep(r: dict, cfg, name: str) -> None:
    """The sweep's table: a gait's figures per value, or (a redesign sweep) the
    optimum's design and step heights per value."""
    if r.get("redesign"):
        names = [c for c in r["columns"] if "." in c]
        print(f"walker: {r['walker']}   sweep of {name}, the design re-optimised at each "
              "value; step heights on a stone one footfall wide")
        print(f"{name:>18} {'outcome':>9} " + " ".join(f"{n.rpartition('.')[2]:>10}"
                                                     for n in names)
              + f" {'objective':>10} {'length':>7} {'period':>7} {'step-up':>8} "
              f"{'step-down':>9}")
        for p in r["points"]:
            if p["outcome"] != "periodic":
                print(f"{p['value']!s:>18} {p['outcome']:>9}")
                continue

            def lim(k, w):
                return format(p[k], f">+{w}.4f") if p[k] is not None else f"{'-':>{w}}"
            print(f"{p['value']!s:>18} {p['outcome']:>9} "
                  + " ".join(f"{p[n]:>10.5g}" for n in names)
                  + f" {p['objective']:>10.3e} {p['step_length']:>7.4f} "
                  f"{p['step_period']:>7.4f} {lim('step_up', 8)} {lim('step_down', 9)}")
        return
    heads = list(cfg.walker.headline)
    print(f"walker: {r['walker']}   sweep of {name}")
    print(f"{name:>18} {'outcome':>9} {'speed':>8} {'length':>8} {'period':>8} "
          f"{'mCOT':>8} {'Froude':>7} " + " ".join(f"{h:>8}" for h in heads))
    for p in r["points"]:
        def num(k, f=".4f"):
            return format(p[k], f) if p.get(k) is not None else "-"
        print(f"{p['value']!s:>18} {p['outcome']:>9} {num('speed'):>8} "
              f"{num('step_length'):>8} {num('step_period'):>8} {num('mcot'):>8} "
              f"{num('froude', '.3f'):>7} " + " ".join(f"{num(h):>8}" for h in heads))
    if r["length_exponent"] is not None:
        print(f"step length ~ speed^{r['length_exponent']:.3f} over the gaits")


def cmd_keys(args) -> int:
    from ._config import ConfigError, describe_keys
    from .walkers import WALKERS

    if args.walker not in WALKERS:
        raise ConfigError(
            f"walker {args.walker!r}: unknown; allowed: {', '.join(sorted(WALKERS))}"
        )
    print(describe_keys(args.walker))
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2
        print(f"jaxwalk: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


INPUT_HELP = "a config (walked to its gait) or a cellmap results folder"


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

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

    sp = sub.add_parser("simulate", help="one rollout from the config's initial state")
    common(sp)
    sp.add_argument("--out", help="also write the result (and trajectory) as .npz")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("cellmap", help="roll out every cell of the config's [grid]")
    common(sp, what="config file, or a bundled config name (optional with --resume)",
           optional=True)
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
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
    sp.add_argument("--sensitivity", type=float, default=None,
                    help="study: the parameter's R (default: the study's value, else "
                    "10 / |start value|)")
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
    sp.set_defaults(func=cmd_continue)

    sp = sub.add_parser("optimize", help="gait design: minimise the config's [optimize] "
                        "objective over its design variables")
    common(sp)
    sp.add_argument("--method", choices=("nelder-mead", "gradient", "both"),
                    default="both", help="Nelder-Mead over the study's walks, the "
                    "gradient method through the differentiable fixed point, or both "
                    "(default)")
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
    sp.set_defaults(func=cmd_optimize)

    sp = sub.add_parser("sweep", help="the gait, mCOT and Froude number at each value of "
                        "the config's [sweep] parameter")
    common(sp, what="config file, or a bundled config name (optional with --resume)",
           optional=True)
    sp.add_argument("--out", help="results folder (default results/CONFIG_NAME)")
    scale(sp)
    sp.set_defaults(func=cmd_sweep)

    sp = sub.add_parser("keys", help="list every config key of a walker")
    sp.add_argument("walker")
    sp.set_defaults(func=cmd_keys)
    return p


class _CompileLog:
    """What XLA compiled during one command (from JAX's monitoring events): the
    programs compiled and their seconds, and those loaded from the compile cache."""

    listening = False
    compiled = loaded = 0
    compile_s = 0.0

    @classmethod
    def start(cls):
        import jax

        if not cls.listening:
            def on_duration(event, secs, **_):
                if event == "/jax/core/compile/backend_compile_duration":
                    cls.compiled += 1
                    cls.compile_s += secs
                elif event == "/jax/compilation_cache/cache_retrieval_time_sec":
                    # a hit: counted above as a compilation, lasting its retrieval
                    cls.compiled -= 1
                    cls.loaded += 1
                    cls.compile_s -= secs

            jax.monitoring.register_event_duration_secs_listener(on_duration)
            cls.listening = True
        cls.compiled = cls.loaded = 0
        cls.compile_s = 0.0

    @classmethod
    def line(cls) -> str:
        return (f"compiled {cls.compiled} program(s) in {max(cls.compile_s, 0.0):.1f} s, "
                f"loaded {cls.loaded} from the compile cache")


def _on_sigint(signum, frame):
    from ._io import INTERRUPT

    INTERRUPT.set()
    raise KeyboardInterrupt


def _join(args) -> int:
    """Join a multi-process run when the command asks for one (before any other
    JAX work); returns 0, or the exit status of a failure (printed)."""
    import os

    from ._runs import _distributed as dist

    if not hasattr(args, "coordinator"):
        return 0  # a single-process command
    try:
        cluster = dist.cluster_from(args.coordinator, args.num_processes, args.process_id)
    except dist.ClusterError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    if cluster is None:
        return 0
    try:
        dist.start(cluster, init_timeout_s=float(os.environ.get("JAXWALK_JOIN_TIMEOUT", 120)),
                   stall_s=float(os.environ.get("JAXWALK_STALL_TIMEOUT", 30)))
    except ConnectionError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return dist.EXIT_LOST_PEER
    return 0


def _reader_gone() -> int:
    """stdout's reader left (`jaxwalk keys kneed | head`): nothing more to say,
    and nothing for Python to fail on when it flushes stdout at exit."""
    import os

    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def main(argv=None) -> int:
    """The `jaxwalk` command as a function: `jaxwalk.main(["cellmap", "compass",
    "--no-plot"])` runs as that command line would, in this process, and returns
    its exit status (0 done, 2 a usage or config error, 130 interrupted); `argv`
    None reads `sys.argv`. `--help`, `--version` and an unknown option raise
    `SystemExit`, as argparse does. JAX is set up by
    [`configure`][jaxwalk.configure] the first time."""
    import os
    import signal
    import threading

    args = build_parser().parse_args(argv)
    from ._config import ConfigError

    _LOADED.clear()
    try:
        _precheck(args)  # before JAX: a bad config answers at once
        if args.func is cmd_keys:
            return cmd_keys(args)  # needs no JAX at all
    except BrokenPipeError:
        return _reader_gone()
    except (ConfigError, OSError) as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    from ._setup import configure

    configure()
    status = _join(args)
    if status:
        return status
    # After the backend is up (it may install handlers of its own).
    import jax

    jax.devices()
    from ._io import INTERRUPT
    from ._runs import _distributed as dist

    INTERRUPT.clear()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, _on_sigint)
    status = 1
    _CompileLog.start()
    try:
        done = args.func(args)
        _log(_CompileLog.line())
        dist.finish()
        return done
    except ConfigError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        status = EXIT_USAGE
    except BrokenPipeError:
        status = _reader_gone()
    except OSError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        status = EXIT_USAGE
    except KeyboardInterrupt:
        print("jaxwalk: interrupted", file=sys.stderr)
        status = 130
    except dist.LostPeer as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        status = dist.EXIT_LOST_PEER
    except Exception:
        if not dist.active():
            raise
        import traceback

        traceback.print_exc()  # then leave at once, below
        status = 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        if dist.active():
            # This process failed: leave at once (JAX's shutdown would wait for the
            # others); their watchdogs report it.
            dist.abandon()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
    return status


if __name__ == "__main__":
    sys.exit(main())
