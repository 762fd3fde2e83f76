"""The full cell map of a walker, against scipy one cell at a time, in the same run.

    python benchmarks/cellmap.py [CONFIG] [--scipy-cells 8] [--seed 0] [--set k=v ...]
                                 [--scipy-methods RK23,RK45] [--skip-scipy]
                                 [--no-compare] [--refine-cells 4] [--refine-tol 1e-9]
                                 [--refine-walk 20] [--finer K]
                                 [--cache DIR] [--warm]
                                 [--json]

CONFIG defaults to the bundled flat-foot walker (configs/flatfoot.toml: the
study's 2560-cell grid); configs/kneed.toml is the kneed walker on the same grid
(the scipy baseline exists for the flat-foot walker only). jaxwalk runs the whole grid with `jaxwalk.cellmap` on
all local devices (one per CPU core); the figures are its wall time (compilation
apart, and with it), cells per second, nanoseconds per cell-step (wall time over
all integration steps of all cells, accepted and rejected) and the outcome counts.

Baseline, measured in the same run: the same walker written by hand in numpy
(benchmarks/flatfoot_reference.py) and integrated one cell at a time with scipy at
the same rtol, atol and largest step, the strategies applied after every step, on a
seeded random sample of `--scipy-cells` cells of the same grid, from the same
initial states. Two scipy methods by default: the pair of the config's solver
(RK23, Bogacki-Shampine 3(2), for bosh3; RK45, Dormand-Prince 5(4), for dopri5 and
tsit5) and scipy's default RK45, what a user of `solve_ivp` gets. Per-cell
figures, for each method:

- scipy seconds per cell on the sample, and per cell-step;
- the scipy time of the whole map, estimated as its cost per simulated second on
  the sample times the seconds all cells of the map simulated (the cells end at
  the same times in both: the end times of the sampled cells are printed side by
  side to back this);
- the ratio per cell: that estimate over jaxwalk's wall time, with and without
  compilation.

The outcomes of the sampled cells are compared between the two.

Early decisions (`cellmap.decide = "early"`, the default) against the study's
test alone: unless `--no-compare`, the same map runs again with `cellmap.decide =
study` (the same compiled programs), and the benchmark prints both wall times,
their ratio, the agreement of the outcomes and gaits cell by cell, and every cell
that differs. Then the gaits after refinement: `--refine-cells` cells decided
early (a seeded sample) and as many that passed the study's test in the second
map walk on from their last footfalls `--refine-walk` footfalls (20) on the step
map integrated at rtol = atol = `--refine-tol` (1e-9); for each gait, the refined
speed, length and period, the largest residual |P(u) - u|, and the largest
relative difference between a cell decided early and one that passed the study's
test. (Newton's method on the step map stalls near 1e-4 at the map's tolerance
and overshoots from the walks' end point at 1e-9: the contacts switch between
integration steps, so the map is smooth only piecewise.) The scipy
estimate of the whole map uses the end times of the study's test, which the
hand-written reference applies.

Compilation: the map runs on an empty compile cache (a fresh temporary folder,
removed at the end; `--cache DIR` keeps it in DIR instead), so its compilation
figure is that of a user's first run. With `--warm`, the same map then runs again
as a new process (`jaxwalk cellmap CONFIG`) on the cache the first one filled:
its wall time as a whole process, its compile (here: loading the programs) and
rollout times, what a user's second run costs. The grid's initial states (every
cell's reduced start solved, in a program traced and compiled on the empty cache)
are timed apart, before the map.

Cost against work: with `--finer K`, the grid's axis with the most values gets K
times as many over the same range (a map of K times the cells; on grids of more
cells than a block, the same programs), mapped after the first in the same run;
the benchmark prints both
maps' rollout times (compilation apart), their ratio against K, and both lane
occupancies (useful cell-steps over the lane-steps computed).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=os.path.join(HERE, "..", "configs",
                                                              "flatfoot.toml"))
    ap.add_argument("--scipy-cells", type=int, default=8, help="cells in the scipy sample")
    ap.add_argument("--seed", type=int, default=0, help="seed of the scipy sample")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--scipy-methods", default=None, metavar="M,M",
                    help="scipy methods of the baseline (RK45, RK23); default: the pair "
                         "of the config's solver (RK23 for bosh3, RK45 for dopri5 and "
                         "tsit5) and scipy's default RK45")
    ap.add_argument("--skip-scipy", action="store_true", help="jaxwalk figures only")
    ap.add_argument("--no-compare", action="store_true",
                    help="skip the second map with the study's test alone")
    ap.add_argument("--refine-cells", type=int, default=4, metavar="K",
                    help="cells of each map refined for the gaits' agreement after "
                         "refinement (0: none)")
    ap.add_argument("--refine-tol", type=float, default=1e-9, metavar="TOL",
                    help="rtol = atol of the step map in the refinement")
    ap.add_argument("--refine-walk", type=int, default=20, metavar="N",
                    help="footfalls (strides per cycle) each refined cell walks on the "
                         "tight step map")
    ap.add_argument("--finer", type=int, default=0, metavar="K",
                    help="also map a grid with K times the values on its longest axis")
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="compile cache folder (default: a fresh temporary one, removed "
                         "at the end)")
    ap.add_argument("--warm", action="store_true",
                    help="then run the same map again as a new process on the filled cache")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    if args.refine_cells < 0:
        ap.error(f"--refine-cells {args.refine_cells}: must be >= 0")
    if args.refine_walk < 1:
        ap.error(f"--refine-walk {args.refine_walk}: must be >= 1")
    if not 0 < args.refine_tol < 1e-3:
        ap.error(f"--refine-tol {args.refine_tol:g}: must be in (0, 1e-3)")
    if args.finer < 0 or args.finer == 1:
        ap.error(f"--finer {args.finer}: K must be >= 2 (0, the default, skips it)")

    import jaxwalk as jw

    try:
        cfg = jw.load_config(args.config, args.set)
    except jw.ConfigError as e:
        print(f"cellmap.py: {e}", file=sys.stderr)
        sys.exit(2)
    tmp = tempfile.mkdtemp(prefix="jaxwalk-bench-")
    try:
        cache = args.cache or os.path.join(tmp, "jit")
        jw.configure(cpu_devices=os.cpu_count() or 1, cache_dir=cache)
        run(args, cfg, cache, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def refined_gaits(cfg, cm, cs, k, tol, walk, seed, log):
    """The gaits after refinement, from the last footfalls of up to `k` cells
    decided early in the map `cm` and of up to `k` cells that passed the study's
    test in the map `cs` (a seeded sample of each, all at once): each walks on
    `walk` steps on the step map integrated at rtol = atol = `tol` (the step map
    iterated; the gait is stable, so they converge onto its fixed point). Newton's
    method is left out: with the contacts switched between integration steps the
    map is smooth only piecewise, and from the point these walks reach, Newton's
    steps overshoot (on eight flat-foot cells, from 7.6e-7 to 3e-4). For each
    gait of `cs`: its candidates' largest residual |P(u) - u|, and the largest
    relative difference of speed, length and period between a cell decided early
    and a cell that passed the study's test."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxwalk as jw
    from jaxwalk._studies._stepmap import (
        left_footfalls,
        map_footfalls,
        map_stats,
        section_step,
        step_options,
    )

    PERIODIC = jw.OUTCOME_NAMES.index("periodic")
    rng = np.random.default_rng(seed)
    early = np.flatnonzero(cm.reason.ravel() == jw.REASON_NAMES.index("contracting"))
    passed = np.flatnonzero(cs.reason.ravel() == jw.REASON_NAMES.index("periodic"))
    if early.size == 0 or passed.size == 0:
        return None
    picks = [np.sort(rng.choice(c, size=min(k, c.size), replace=False))
             for c in (early, passed)]
    model = cfg.model()
    rows, gait = [], []
    for res, pick in zip((cm, cs), picks):
        n = res.outcome.size
        rows.append(left_footfalls(model.structure, res.section_state.reshape(n, -1)[pick],
                                   res.n_steps.ravel()[pick]))
        gait.append(res.gait_id.ravel()[pick])
    period = float(np.nanmax(cs.gait_period.ravel()[cs.outcome.ravel() == PERIODIC]))
    opts = step_options(dataclasses.replace(cfg.options, rtol=tol, atol=tol), period)
    k_map = map_footfalls(opts)
    log(f"refining the gaits of {len(picks[0])} cells decided early and "
        f"{len(picks[1])} that passed the study's test: {walk} more "
        f"{'strides' if k_map == 2 else 'footfalls'} each at rtol = atol = {tol:g} "
        "(the first compiles the step map) ...")
    step = jax.jit(jax.vmap(section_step(model, opts)))  # u -> (P(u), its rollout)
    u = jnp.asarray(np.concatenate(rows)[:, 1:])
    t0 = time.perf_counter()
    for i in range(walk):
        u = jax.block_until_ready(step(u)[0])
        if (i + 1) % 5 == 0 or i + 1 == walk:
            log(f"  {i + 1}/{walk} ({time.perf_counter() - t0:.1f} s)")
    pu, res = jax.device_get(step(u))  # one more: the residual and the gait's figures
    residual = np.max(np.abs(pu - np.asarray(u)), axis=1)
    stats = np.array([map_stats(jax.tree_util.tree_map(lambda x, j=j: x[j], res), k_map)
                      for j in range(len(pu))])  # (speed, length, period)
    n_a = len(picks[0])
    ids = np.concatenate(gait)
    out = []
    for g in sorted(set(ids[n_a:].tolist())):
        a = np.flatnonzero(ids[:n_a] == g)
        b = n_a + np.flatnonzero(ids[n_a:] == g)
        both = np.concatenate([a, b])
        diff = np.abs(stats[a][:, None] - stats[b][None]) / np.abs(stats[b][None])
        out.append(dict(gait=int(g), early_cells=int(a.size), study_cells=int(b.size),
                        largest_residual=float(np.max(residual[both])),
                        not_finite=int(np.sum(~np.all(np.isfinite(stats[both]), axis=1))),
                        speed=float(stats[b[0], 0]), step_length=float(stats[b[0], 1]),
                        step_period=float(stats[b[0], 2]),
                        rel_diff=float(np.max(diff)) if a.size else None))
    return dict(tol=tol, walk=walk, early_cells=n_a, study_cells=len(picks[1]),
                gaits=out)


def run(args, cfg, cache, tmp):
    import jax
    import numpy as np

    import jaxwalk as jw
    from jaxwalk._studies._cellgrid import grid_states
    from jaxwalk._studies._cellmap import parse_grid
    from jaxwalk._studies._progress import stderr_progress

    n_cpu = os.cpu_count() or 1
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    o = cfg.options
    pair = {"bosh3": "RK23"}.get(o.solver, "RK45")
    methods = (args.scipy_methods.split(",") if args.scipy_methods
               else list(dict.fromkeys([pair, "RK45"])))
    for m in methods:
        if m not in ("RK45", "RK23"):
            sys.exit(f"--scipy-methods: {m!r} is not one of RK45, RK23")
    axes = parse_grid(cfg)
    t0 = time.perf_counter()
    _, ys = grid_states(cfg, axes)
    states_s = time.perf_counter() - t0
    n = len(ys)
    n_dev = len(jax.local_devices())
    log(f"{cfg.walker.name}: {n} cells, {n_dev} devices ({jax.default_backend()}), "
        f"{n_cpu} cores; their initial states in {states_s:.2f} s (traced, compiled "
        "and solved)")

    t0 = time.perf_counter()
    cm = jw.cellmap(cfg, progress=stderr_progress(n, float(o.t_max)))
    total_s = time.perf_counter() - t0
    steps = cm.integration_steps.ravel().astype(np.int64)
    outcome = cm.outcome.ravel()
    figures = dict(
        walker=cfg.walker.name, cells=n, devices=n_dev, cores=n_cpu,
        solver=o.solver, rtol=o.rtol, atol=o.atol, dt_max=o.dt_max,
        wall_s=cm.wall_s, compile_s=cm.compile_s, total_s=total_s, initial_states_s=states_s,
        cells_per_s=n / cm.wall_s, ns_per_cell_step=cm.wall_s / steps.sum() * 1e9,
        integration_steps=int(steps.sum()), simulated_s=float(cm.t_end.sum()),
        outcomes=cm.outcome_counts(), gaits=len(cm.gaits),
        lane_occupancy=cm.lane_occupancy, decide=cfg.extra["cellmap"]["decide"], decided_early=cm.summary()["decided_early"],
    )
    if args.warm:
        log("the same map as a new process, on the compile cache the first filled ...")
        env = dict(os.environ, JAXWALK_CACHE_DIR=cache, JAXWALK_CPU_DEVICES=str(n_cpu))
        cmd = [sys.executable, "-m", "jaxwalk", "cellmap", args.config, "--json",
               "--no-plot", "--out", os.path.join(tmp, "warm")]
        for kv in args.set:
            cmd += ["--set", kv]
        t = time.perf_counter()
        p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, text=True)
        if p.returncode:
            sys.exit(f"the warm run failed (exit {p.returncode})")
        summ = json.loads(p.stdout)
        figures["warm"] = dict(total_s=time.perf_counter() - t, wall_s=summ["wall_s"],
                               compile_s=summ["compile_s"], outcomes=summ["outcomes"])
    t_ref = cm.t_end.ravel()  # end times under the study's test (what scipy applies)
    if figures["decide"] == "early" and not args.no_compare:
        log("the same map with the study's test alone (cellmap.decide = study) ...")
        cs = jw.cellmap(jw.load_config(args.config, [*args.set, "cellmap.decide=study"]),
                        progress=stderr_progress(n, float(o.t_max)))
        t_ref = cs.t_end.ravel()
        a, b = cm.outcome.ravel(), cs.outcome.ravel()
        ga, gb = cm.gait_id.ravel(), cs.gait_id.ravel()
        differ = np.flatnonzero((a != b) | (ga != gb))
        gait_rel = []
        for x, y in zip(cm.gaits, cs.gaits):
            gait_rel.append(max(abs(x[k] - y[k]) / abs(y[k])
                                for k in ("speed", "step_length", "step_period")))
        figures["study"] = dict(
            wall_s=cs.wall_s, compile_s=cs.compile_s, outcomes=cs.outcome_counts(),
            lane_occupancy=cs.lane_occupancy,
            gaits=len(cs.gaits), speedup=cs.wall_s / cm.wall_s,
            agree=int(n - len(differ)), agree_pct=100.0 * (n - len(differ)) / n,
            gait_rel_diff=gait_rel, simulated_s=float(cs.t_end.sum()),
            differ=[dict(cell=int(i), early=jw.OUTCOME_NAMES[int(a[i])],
                         early_reason=jw.REASON_NAMES[int(cm.reason.ravel()[i])],
                         early_gait=int(ga[i]), study=jw.OUTCOME_NAMES[int(b[i])],
                         study_reason=jw.REASON_NAMES[int(cs.reason.ravel()[i])],
                         study_gait=int(gb[i])) for i in differ],
        )
        if args.refine_cells:
            figures["study"]["refined"] = refined_gaits(
                cfg, cm, cs, args.refine_cells, args.refine_tol, args.refine_walk,
                args.seed, log)

    if args.finer > 1:
        longest = max(axes, key=lambda a: len(a.values))
        count = len(longest.values) * args.finer
        sets = [*args.set, f"grid.{longest.name}.count={count}"]
        fine_cfg = jw.load_config(args.config, sets)
        n_fine = n * args.finer
        log(f"the grid {args.finer}x finer ({longest.name}: {count} values, {n_fine} "
            "cells) ...")
        cf = jw.cellmap(fine_cfg, progress=stderr_progress(n_fine, float(o.t_max)))
        fine_steps = int(cf.integration_steps.sum())
        figures["finer"] = dict(
            factor=args.finer, axis=longest.name, cells=int(cf.outcome.size),
            wall_s=cf.wall_s, compile_s=cf.compile_s, ratio=cf.wall_s / cm.wall_s,
            steps_ratio=fine_steps / figures["integration_steps"], lane_occupancy=cf.lane_occupancy,
            outcomes=cf.outcome_counts(), gaits=len(cf.gaits),
            ns_per_cell_step=cf.wall_s / fine_steps * 1e9)

    if not args.skip_scipy and cfg.walker.name != "flatfoot":
        log(f"no hand-written scipy reference of the {cfg.walker.name} walker: jaxwalk "
            "figures only")
    if not args.skip_scipy and cfg.walker.name == "flatfoot":
        import flatfoot_reference as ref

        ff = ref.FlatFoot(cfg.params, o)
        rng = np.random.default_rng(args.seed)
        sample = np.sort(rng.choice(n, size=min(args.scipy_cells, n), replace=False))
        t_end = t_ref
        figures["scipy"] = {}
        for method in methods:
            rows = []
            for k, i in enumerate(sample):
                t = time.perf_counter()
                oc, n_steps, n_iter, t_sc, speed = ff.rollout(ys[i], scipy_method=method)
                dt = time.perf_counter() - t
                rows.append(dict(cell=int(i), scipy_s=dt, scipy_steps=n_iter,
                                 jaxwalk_steps=int(steps[i]),
                                 scipy_outcome=jw.OUTCOME_NAMES[oc],
                                 jaxwalk_outcome=jw.OUTCOME_NAMES[int(outcome[i])],
                                 scipy_t_end=t_sc, jaxwalk_t_end=float(t_end[i])))
                log(f"scipy {method} cell {k + 1}/{len(sample)} (#{i}): "
                    f"{jw.OUTCOME_NAMES[oc]} after {t_sc:.2f} s simulated, {n_iter} steps, "
                    f"{dt:.1f} s")
            sc_s = sum(r["scipy_s"] for r in rows)
            sc_steps = sum(r["scipy_steps"] for r in rows)
            # The whole map by scipy: its cost per simulated second on the sample
            # times the seconds every cell of the map simulated (the methods may
            # differ in steps per second; the simulated time is the walker's).
            per_sim_s = sc_s / sum(r["scipy_t_end"] for r in rows)
            map_est = per_sim_s * float(t_end.sum())
            figures["scipy"][method] = dict(
                sample=rows, s_per_cell=sc_s / len(rows), ns_per_step=sc_s / sc_steps * 1e9,
                s_per_simulated_s=per_sim_s, map_estimate_s=map_est,
                ratio_per_cell=map_est / cm.wall_s,
                ratio_per_cell_with_compile=map_est / (cm.wall_s + cm.compile_s),
                outcome_agreement=sum(r["scipy_outcome"] == r["jaxwalk_outcome"]
                                      for r in rows),
            )

    f = figures
    if args.json:  # the figures alone on stdout (the progress went to stderr)
        print(json.dumps(f))
        return
    print(f"{f['walker']} cell map: {f['cells']} cells on {f['devices']} devices "
          f"({f['cores']} cores); {f['solver']} rtol={f['rtol']:g} atol={f['atol']:g} "
          f"dt_max={f['dt_max']:g} s")
    print(f"  wall {f['wall_s']:.1f} s + compile {f['compile_s']:.1f} s "
          f"(= {f['wall_s'] + f['compile_s']:.1f} s; {f['total_s']:.1f} s with setup); "
          f"the grid's initial states {f['initial_states_s']:.2f} s before it")
    print(f"  {f['cells_per_s']:.1f} cells/s, {f['ns_per_cell_step']:.0f} ns per cell-step, "
          f"{f['integration_steps']} integration steps, {f['simulated_s']:.0f} s simulated, "
          f"lane occupancy {f['lane_occupancy']:.2f}")
    print(f"  outcomes {f['outcomes']}, {f['gaits']} distinct gaits; decide = "
          f"{f['decide']} ({f['decided_early']} cells decided early)")
    if "warm" in f:
        w = f["warm"]
        print(f"a second run as a new process, warm compile cache: {w['total_s']:.1f} s "
              f"in all (rollouts {w['wall_s']:.1f} s, loading the programs "
              f"{w['compile_s']:.1f} s); outcomes {w['outcomes']}")
    if "study" in f:
        st = f["study"]
        print(f"the study's test alone: wall {st['wall_s']:.1f} s, {st['simulated_s']:.0f} s "
              f"simulated, lane occupancy {st['lane_occupancy']:.2f}; early decisions "
              f"{st['speedup']:.2f}x faster")
        print(f"  outcomes {st['outcomes']}, {st['gaits']} distinct gaits")
        print(f"  agreement: {st['agree']}/{f['cells']} cells ({st['agree_pct']:.2f} %) in "
              f"outcome and gait; gaits' largest relative difference (speed, length, "
              f"period): {', '.join(f'{r:.1e}' for r in st['gait_rel_diff']) or '-'}")
        if "refined" in st and st["refined"] is None:
            print("  refined: none (no cell decided early, or none passed the study's "
                  "test)")
        if st.get("refined"):
            rf = st["refined"]
            print(f"  refined ({rf['early_cells']} cells decided early and "
                  f"{rf['study_cells']} that passed the study's test, each walked on "
                  f"{rf['walk']} footfalls at rtol = atol = {rf['tol']:g}):")
            for g in rf["gaits"]:
                print(f"    gait {g['gait']}: {g['speed']:.9f} m/s, {g['step_length']:.9f} "
                      f"m in {g['step_period']:.9f} s; {g['early_cells']} + "
                      f"{g['study_cells']} cells, largest residual "
                      f"{g['largest_residual']:.1e} ({g['not_finite']} not finite); "
                      "early against study: largest relative difference "
                      + (f"{g['rel_diff']:.1e}" if g["rel_diff"] is not None
                         else "- (no cell of it decided early in the sample)"))
        for r in st["differ"]:
            print(f"  cell {r['cell']}: early {r['early']} ({r['early_reason']}, gait "
                  f"{r['early_gait']}), study {r['study']} ({r['study_reason']}, gait "
                  f"{r['study_gait']})")
    if "finer" in f:
        fi = f["finer"]
        print(f"{fi['factor']}x finer ({fi['axis']}): {fi['cells']} cells, wall "
              f"{fi['wall_s']:.1f} s + compile {fi['compile_s']:.1f} s: {fi['ratio']:.2f}x "
              f"the first map's rollout time for {fi['factor']}x the cells "
              f"({fi['steps_ratio']:.2f}x its integration steps); "
              f"{fi['ns_per_cell_step']:.0f} ns per cell-step; lane occupancy "
              f"{fi['lane_occupancy']:.2f} against {f['lane_occupancy']:.2f}")
        print(f"  outcomes {fi['outcomes']}, {fi['gaits']} distinct gaits")
    for method, sc in f.get("scipy", {}).items():
        print(f"scipy {method} one cell at a time, {len(sc['sample'])} random cells:")
        print(f"  {'cell':>6} {'scipy s':>8} {'scipy steps':>12} {'jaxwalk steps':>14} "
              f"{'scipy t_end':>12} {'jaxwalk t_end':>14} {'scipy outcome':>14} "
              f"{'jaxwalk outcome':>16}")
        for r in sc["sample"]:
            print(f"  {r['cell']:>6} {r['scipy_s']:>8.1f} {r['scipy_steps']:>12} "
                  f"{r['jaxwalk_steps']:>14} {r['scipy_t_end']:>12.4f} "
                  f"{r['jaxwalk_t_end']:>14.4f} {r['scipy_outcome']:>14} "
                  f"{r['jaxwalk_outcome']:>16}")
        print(f"  {sc['s_per_cell']:.1f} s per cell, {sc['ns_per_step']:.0f} ns per "
              f"cell-step; outcomes agree on {sc['outcome_agreement']}/{len(sc['sample'])}")
        print(f"  whole map by scipy {method} (estimated): {sc['map_estimate_s']:.0f} s")
        print(f"jaxwalk vs scipy {method} per cell: {sc['ratio_per_cell']:.0f}x "
              f"({sc['ratio_per_cell_with_compile']:.0f}x with compilation)")


if __name__ == "__main__":
    main()
