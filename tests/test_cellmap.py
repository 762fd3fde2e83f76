"""Cell mapping: small grids, determinism, retirement, outputs and bad input."""

import dataclasses
import json
import logging
import os

import jax
import numpy as np
import pytest
from helpers import COMPASS_COARSE

import jaxwalk as jw
from jaxwalk import cellmap, load_config, main
from jaxwalk.internal import (
    BLOCK_OVERHEAD_LANES,
    EarlyDecision,
    RunChunks,
    block_sizes,
    grid_states,
    parse_grid,
    pick_block,
    run_cells,
)

CONFIG = "configs/compass.toml"
# Eight cells: four fall within a second, four walk into the gait (one of them
# decided early) by 7 s. On the coarser step cap (tests/helpers.py) they end the
# same way at the same times as on the config's, on the same gait (speeds within
# 1e-6 m/s, measured).
SMALL = [
    "grid.theta_h={lo=0.5,hi=0.52,count=2}",
    "grid.omega_right_leg={lo=-2.3,hi=-1.5,count=2}",
    "grid.omega_left_leg={lo=-2.0,hi=1.0,count=2}",
    "integrate.t_max=10.0",
    COMPASS_COARSE,
]


@pytest.fixture(scope="module")
def small_cfg():
    return load_config(CONFIG, SMALL)


class _Lines(logging.Handler):
    def __init__(self):
        super().__init__(logging.INFO)
        self.text = ""

    def emit(self, record):
        self.text += record.getMessage() + "\n"


@pytest.fixture(scope="module")
def small_run(small_cfg):
    """The small grid's map from Python without a progress callback, and what it
    logged (the progress goes to the logger "jaxwalk")."""
    log, lines = logging.getLogger("jaxwalk"), _Lines()
    level = log.level
    log.addHandler(lines)
    log.setLevel(logging.INFO)
    try:
        cm = cellmap(small_cfg)
    finally:
        log.removeHandler(lines)
        log.setLevel(level)
    return cm, lines.text


@pytest.fixture(scope="module")
def small_map(small_run):
    return small_run[0]


# the same cells with periodicity per gait cycle of two footfalls
CYCLE = [*SMALL, "periodicity.per='cycle'"]


@pytest.fixture(scope="module")
def cycle_map():
    return cellmap(load_config(CONFIG, CYCLE))


def test_small_grid_matches_single_rollouts(small_cfg, small_run, small_map):
    # (its determinism: the command line maps the same grid bit for bit below)
    assert "cells decided" in small_run[1] and "compiling the rollout" in small_run[1]
    assert small_map.outcome.shape == (2, 2, 2)
    pts, ys = grid_states(small_cfg, parse_grid(small_cfg))
    model = small_cfg.model()
    early = jw.REASON_NAMES.index("contracting")
    assert np.sum(small_map.reason == early) >= 1  # the default decides early
    # Single rollouts of one cell of each kind (decided early, periodic by the
    # study's test, neither): each costs as much as the whole batch.
    outcome, reason = small_map.outcome.ravel(), small_map.reason.ravel()
    periodic = outcome == jw.OUTCOME_NAMES.index("periodic")
    kinds = [reason == early, periodic & (reason != early), ~periodic]
    picked = [int(np.flatnonzero(k)[0]) for k in kinds if k.any()]
    assert len(picked) >= 2
    for i in picked:
        r = jw.simulate(model, ys[i], small_cfg.options)
        idx = np.unravel_index(i, (2, 2, 2))
        assert int(r.outcome) == small_map.outcome[idx]
        if small_map.reason[idx] == early:
            # decided before the study's test: fewer steps, the gait's statistics
            # (which the study's test reproduces to its eps_c of 5e-5 m/s)
            assert small_map.n_steps[idx] < int(r.n_steps)
            np.testing.assert_allclose(small_map.gait_speed[idx], float(r.gait_speed),
                                       rtol=1e-3)
            continue
        assert int(r.n_steps) == small_map.n_steps[idx]
        # a separately compiled program: rounding differences only
        np.testing.assert_allclose(small_map.gait_speed[idx], float(r.gait_speed), rtol=1e-9)
    counts = small_map.outcome_counts()
    assert sum(counts.values()) == 8 and counts["periodic"] >= 1
    assert len(small_map.gaits) >= 1 and small_map.gaits[0]["cells"] == counts["periodic"]


FLATFOOT_SMALL = [
    "grid.omega_right_foot={lo=-1.6428571428571432,hi=-1.0714285714285716,count=2}",
    "grid.omega_right_leg={lo=-2.2142857142857144,hi=-1.6428571428571432,count=2}",
    "grid.omega_left_leg={lo=-4.5,hi=-3.928571428571429,count=2}",
    "grid.theta_h={lo=0.7199483164476609,hi=0.7199483164476609,count=1}",
]


# Sixteen cells of the kneed walker's grid (configs/kneed_walking.toml): two
# values of omega_right_foot, the whole omega_left_leg axis, omega_right_leg and
# theta_h at one value each. One falls, two time out, thirteen walk into its gait;
# on this machine one of them (the fifteenth) is decided early, 3 s before the
# study's test decides it. The walker's transients are sensitive to rounding: the
# same cells in a grid of two end at other times (another CPU may decide another
# cell early, or none).
KNEED_SMALL = [
    "grid.omega_right_foot={lo=-4.5,hi=-3.928571428571429,count=2}",
    "grid.omega_right_leg={lo=-1.0714285714285716,hi=-1.0714285714285716,count=1}",
    "grid.theta_h={lo=0.7853981633974483,hi=0.7853981633974483,count=1}",
]


# rtol: the early cells carry the statistics of a cell that passed the study's
# test, and the study's test on each cell reproduces its gait's mean speed to the
# test's eps_c: the two agree to twice eps_c relative to the speed (compass and
# flat-foot: 5e-5 m/s of 0.43 and 1.25 m/s, 2e-4 relative kept from before;
# kneed walker: 5e-4 m/s of 0.794 m/s, 1.3e-3). Per cycle the study's test
# passes the compass cells on cycles whose periods still differ by up to 3e-4
# (measured 0.97767 to 0.97796 s; speeds within 1.2e-4): 4e-4.
@pytest.mark.parametrize("config,sets,rtol", [
    (CONFIG, SMALL, 2e-4),
    (CONFIG, CYCLE, 4e-4),
    # eight cells of the study's flat-foot grid: two fall, six walk into its gait
    # (its programs serve test_make_config_and_flatfoot_grid below too)
    ("configs/flatfoot.toml", FLATFOOT_SMALL, 2e-4),
    pytest.param("configs/kneed_walking.toml", KNEED_SMALL, 1.3e-3, marks=pytest.mark.slow),
], ids=["compass", "compass_cycle", "flatfoot", "kneed"])
def test_early_decisions_agree_with_the_study_test(config, sets, rtol, request):
    # The reference is the study's own test run on the same cells: a cell decided
    # early (its footfalls contracting onto a gait found) must end in the outcome
    # and the gait that the study's test gives it.
    study = cellmap(load_config(config, [*sets, "cellmap.decide=study"]))
    fixture = {id(SMALL): "small_map", id(CYCLE): "cycle_map"}.get(id(sets))
    fast = (request.getfixturevalue(fixture) if fixture
            else cellmap(load_config(config, sets)))
    early = fast.reason == jw.REASON_NAMES.index("contracting")
    assert early.sum() >= 1 and study.summary()["decided_early"] == 0
    np.testing.assert_array_equal(fast.outcome, study.outcome)
    np.testing.assert_array_equal(fast.gait_id, study.gait_id)
    assert len(fast.gaits) == len(study.gaits)
    # (gait_tol groups the cells)
    np.testing.assert_allclose(fast.gait_speed[early], study.gait_speed[early], rtol=rtol)
    np.testing.assert_allclose(fast.gait_period[early], study.gait_period[early], rtol=rtol)
    for a, b in zip(fast.gaits, study.gaits):
        assert a["cells"] == b["cells"]
        np.testing.assert_allclose(a["speed"], b["speed"], rtol=rtol)
    # they stop sooner; the others run exactly as under the study's test
    assert np.all(fast.t_end[early] < study.t_end[early])
    np.testing.assert_array_equal(fast.t_end[~early], study.t_end[~early])


def test_a_map_per_cycle_finds_the_gait_of_two_steps(small_map, cycle_map):
    # Reference: the same cells per footfall. The compass gait is period one, so
    # per cycle the same cells walk into it and its cycle is two of its steps:
    # twice the length and period, the same speed (to the periodicity test's
    # spread: per footfall the cells' gait periods differ by 1.8e-4, per cycle
    # by 3e-4, measured; speeds by 1.2e-4)
    np.testing.assert_array_equal(cycle_map.outcome, small_map.outcome)
    assert len(cycle_map.gaits) == len(small_map.gaits) == 1
    (c,), (f,) = cycle_map.gaits, small_map.gaits
    assert c["cells"] == f["cells"]
    assert c["step_period"] == pytest.approx(2 * f["step_period"], rel=5e-4)
    assert c["step_length"] == pytest.approx(2 * f["step_length"], rel=5e-4)
    assert c["speed"] == pytest.approx(f["speed"], rel=2e-4)
    assert cycle_map.summary()["decided_early"] >= 1


def test_retiring_cells_changes_nothing(small_cfg):
    pts, ys = grid_states(small_cfg, parse_grid(small_cfg))
    model = small_cfg.model()
    # 3 s of the 10: cells fall, walk and retire on the way; t_max is traced, so
    # the programs are those of the map above
    opts = dataclasses.replace(small_cfg.options, t_max=3.0)
    once, _ = run_cells(model, ys, opts, chunk_steps=10**7)
    chunked, info = run_cells(model, ys, opts, chunk_steps=2500)
    assert info["chunks"] > 3
    whole = jw.batched_rollout(model, ys, opts)
    for name in ("outcome", "n_steps", "step_speed", "section_y", "y_end", "t_end"):
        np.testing.assert_array_equal(np.asarray(getattr(once, name)),
                                      np.asarray(getattr(chunked, name)),
                                      err_msg=f"mismatch: {name}")
        np.testing.assert_array_equal(np.asarray(getattr(once, name)),
                                      np.asarray(getattr(whole, name)),
                                      err_msg=f"mismatch: {name}")


def test_checkpoints_written_in_the_background(small_cfg):
    # Checkpoints are written in a thread of their own while the next chunk runs:
    # each must hold its chunk's states as they were when the chunk ended (the
    # reference: copies taken then, in the map's thread), and a write that fails
    # must stop the map with its error.
    pts, ys = grid_states(small_cfg, parse_grid(small_cfg))
    model, n = small_cfg.model(), len(ys)
    opts = dataclasses.replace(small_cfg.options, t_max=3.0)

    class Copies(RunChunks):  # no folder: each chunk's states copied at its end
        def __init__(self):
            super().__init__(None, np.arange(n), np.arange(n), n, False)
            self.saved = []

        def save(self, states, t, chunks):
            self.saved.append([np.array(a) for a in jax.tree.leaves(states)])

    class Disk:  # a results folder's checkpoints, kept in memory
        def __init__(self, full_after=None):
            self.saved, self.full_after = [], full_after

        def save_part(self, process, chunk, arrays, meta):
            if self.full_after is not None and len(self.saved) >= self.full_after:
                raise OSError(28, "No space left on device")
            self.saved.append([np.array(arrays[f"s{i}"]) for i in range(len(arrays) - 1)])

    ref = Copies()
    run_cells(model, ys, opts, chunk_steps=2500, chunks_io=ref)
    disk = Disk()
    run_cells(model, ys, opts, chunk_steps=2500,
              chunks_io=RunChunks(disk, np.arange(n), np.arange(n), n, False))
    assert len(disk.saved) == len(ref.saved) > 3
    for a, b in zip(disk.saved, ref.saved):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    full = Disk(full_after=2)
    with pytest.raises(OSError, match="No space left"):
        run_cells(model, ys, opts, chunk_steps=2500,
                  chunks_io=RunChunks(full, np.arange(n), np.arange(n), n, False))
    assert len(full.saved) == 2


def test_cli_cellmap_outputs(capsys, tmp_path, small_map):
    out = tmp_path / "run"
    code = main(["cellmap", CONFIG, *sum([["--set", s] for s in SMALL], []),
                 "--out", str(out), "--json", "--format", "netcdf"])
    stdout, stderr = capsys.readouterr()
    assert code == 0
    summary = json.loads(stdout)
    assert set(summary) >= {"walker", "cells", "outcomes", "gaits", "wall_s", "compile_s"}
    assert summary["cells"] == 8 and set(summary["outcomes"]) == {
        "periodic", "fell", "timeout", "diverged"}
    assert "cells decided" in stderr  # progress on stderr
    # the compilation is announced before the first progress line
    assert -1 < stderr.find("compiling the rollout programs") < stderr.find("cells decided")
    assert sorted(os.listdir(out)) == ["cellmap_gait.png", "cellmap_outcome.png",
                                       "results.nc", "results.npz", "run.json",
                                       "summary.json"]
    man = json.loads((out / "run.json").read_text())  # the record of a complete run
    assert list(man["runs"]) == ["cellmap"]
    run = man["runs"]["cellmap"]
    assert run["status"] == "complete" and run["command"] == "cellmap"
    assert sorted(run["files"]) == ["cellmap_gait.png", "cellmap_outcome.png", "results.nc",
                                    "results.npz", "summary.json"]
    import xarray as xr

    with np.load(out / "results.npz") as f, xr.open_dataset(out / "results.nc",
                                                            engine="h5netcdf") as ds:
        assert f["outcome"].shape == (2, 2, 2)
        # the same grid mapped again (from the command line): the same cells bit
        # for bit
        for name in ("outcome", "reason", "n_steps", "t_end", "gait_speed",
                     "section_state", "final_speed"):
            np.testing.assert_array_equal(f[name], getattr(small_map, name),
                                          err_msg=f"mismatch: {name}")
        assert list(f["axis_theta_h"]) == [0.5, 0.52]
        # the codes' names travel with the codes
        assert list(f["outcome_names"]) == list(jw.OUTCOME_NAMES)
        assert list(f["reason_names"]) == list(jw.REASON_NAMES)
        # the NetCDF file, read by xarray: the same grid and values, labelled
        assert ds["outcome"].dims == ("theta_h", "omega_right_leg", "omega_left_leg")
        assert list(ds["theta_h"].values) == [0.5, 0.52]
        assert ds["theta_h"].attrs["units"] == "rad"
        for name in ("outcome", "reason", "gait_id", "n_steps", "t_end", "gait_speed",
                     "step_speed", "section_state"):
            np.testing.assert_array_equal(ds[name].values, f[name], err_msg=name)
        assert ds["outcome"].attrs["flag_meanings"].split() == list(jw.OUTCOME_NAMES)
        assert ds["gait_speed"].attrs["units"] == "m/s"
        assert json.loads(ds.attrs["gaits"])[0]["cells"] == summary["gaits"][0]["cells"]
    assert json.loads((out / "summary.json").read_text())["cells"] == 8


def test_first_stops_early(capsys, tmp_path):
    code = main(["cellmap", CONFIG, *sum([["--set", s] for s in SMALL], []),
                 "--out", str(tmp_path), "--json", "--first"])
    summary = json.loads(capsys.readouterr()[0])
    assert code == 0 and summary["outcomes"]["periodic"] >= 1
    # stopped at the chunk of the first gait: cells still walking there were left
    # short of t_max (a map run to its end leaves none walking before t_max)
    with np.load(tmp_path / "results.npz") as f:
        walking = f["outcome"] == list(f["outcome_names"]).index("walking")
        t_end = f["t_end"]
    assert walking.any() and (t_end[walking] < 10.0 - 1e-9).all(), t_end[walking]


BAD = [
    ("grid.theta_h={lo=0.4,hi=0.5,count=0}", "grid.theta_h.count"),
    ("grid.theta_h={lo=0.6,hi=0.5,count=2}", "grid.theta_h.lo"),
    ("grid.omega_right_foot={lo=-1,hi=0,count=2}", "grid.omega_right_foot"),
    # the whole message, its table's braces single (not a literal "}}")
    ("grid.theta_h=3", "grid.theta_h = 3: must be a table { lo = .., hi = .., count = .. }\n"),
    ("params.k_h=1", "params.k_h"),  # a flat-foot key in a compass config
]


@pytest.mark.parametrize("override,key", BAD)
def test_bad_grid_exits_2(capsys, tmp_path, override, key):
    code = main(["cellmap", CONFIG, "--set", override, "--out", str(tmp_path / "o")])
    err = capsys.readouterr()[1]
    assert code == 2 and len(err.strip().splitlines()) == 1 and key in err, err
    assert not (tmp_path / "o" / "results.npz").exists()


def test_empty_grid_and_unwritable_folder(capsys, tmp_path):
    src = open(CONFIG).read().split("[grid]")[0]
    p = tmp_path / "nogrid.toml"
    p.write_text(src)
    assert main(["cellmap", str(p), "--out", str(tmp_path / "o")]) == 2
    assert "[grid]: empty" in capsys.readouterr()[1]
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["cellmap", CONFIG, "--out", str(blocker / "sub")]) == 2
    assert "cannot be created" in capsys.readouterr()[1]


def test_make_config_and_flatfoot_grid():
    # A cell map set up in Python, on the flat-foot walker: the same machinery.
    cfg = jw.make_config(
        "flatfoot",
        {"k_c": 1e6, "c_c": 5e6, "slope_deg": 1.567},
        initial={"omega_right_foot": -0.5},
        grid={"omega_right_leg": {"lo": -1.8333, "hi": -1.8333, "count": 1},
              "omega_left_leg": {"lo": -4.5, "hi": -1.8333, "count": 2},
              "theta_h": {"lo": 0.6545, "hi": 0.6545, "count": 1}},
        # the solver of configs/flatfoot.toml: the programs of the early-decision
        # test above serve this map too (only floats differ)
        integrate={"t_max": 1.2, "dt_max": 1e-3, "solver": "bosh3"},
    )
    cm = cellmap(cfg)
    assert cm.walker == "flatfoot" and cm.outcome.shape == (1, 2, 1)
    # each cell as its own rollout: the same steps, to the map's tolerance (rtol =
    # atol = 1e-5 a step; the single and the batched program step differently:
    # measured 7.3e-5 and 9.7e-6 between their last footfall states)
    _, ys = grid_states(cfg, parse_grid(cfg))
    for i, y0 in enumerate(ys):
        r = jax.device_get(jw.simulate(cfg.model(), y0, cfg.options))
        assert int(r.outcome) == cm.outcome.reshape(-1)[i]
        assert int(r.n_steps) == cm.n_steps.reshape(-1)[i] >= 2
        np.testing.assert_allclose(cm.section_state.reshape(2, -1)[i],
                                   np.asarray(r.section_y)[int(r.n_steps)], atol=3e-4)
    with pytest.raises(jw.ConfigError, match="params.wheel"):
        jw.make_config("flatfoot", {"wheel": 1.0})


def test_interrupted_cellmap_writes_nothing(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    # the small map of the tests above: its programs come from the compile cache
    # (10 s simulated a cell: the map runs for many chunks after its first line)
    p = subprocess.Popen([sys.executable, "-m", "jaxwalk", "cellmap", CONFIG,
                          *sum([["--set", s] for s in SMALL], []), "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # wait until the map is running (its first progress line), then Ctrl-C
    deadline = time.monotonic() + 120
    seen = []
    while time.monotonic() < deadline:
        line = p.stderr.readline()
        seen.append(line)
        if "cells decided" in line or not line:
            break
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    err = "".join(seen) + err
    assert p.returncode == 130 and "interrupted" in err, err
    # no results, only the record of the unfinished run and how to carry on
    assert sorted(f.name for f in out.iterdir()) in (["run.json"], ["checkpoint", "run.json"])
    assert json.loads((out / "run.json").read_text())["runs"]["cellmap"]["status"] == "running"
    assert not (out / ".lock").exists()  # released on the way out
    assert f"--resume {out}" in err


class _Stream:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_lines_and_the_terminal_bar():
    from jaxwalk.internal import stderr_progress

    counts = np.array([0, 0, 1, 0, 0])
    # a log file or a pipe: one plain line per chunk, the estimate from the second
    # (chunk 2 cost 4 s for 0.5 s simulated with 9 cells running: 8/9 s per cell
    # and simulated second; 3 cells still running, 4 s to go: 10.7 s)
    log = _Stream(False)
    show = stderr_progress(10, 5.0, stream=log)
    show(0.5, 9, counts, 2.0)
    show(1.0, 3, counts, 6.0)
    lines = log.text.splitlines()
    assert len(lines) == 2 and "s left" not in lines[0]
    assert "t =   1.0 of 5 s simulated | 7/10 cells decided" in lines[1]
    assert lines[1].endswith("<~11 s left")
    # an estimate above ten times the wall time so far is left out (the first
    # chunks, all cells running and compiling: the flat-foot map's first read
    # "<~7261 s left" at 3.4 s of a 93 s map)
    show(1.5, 3, counts, 6.5)
    assert log.text.splitlines()[2].endswith("<~4 s left")
    show(1.6, 3, counts, 16.5)
    assert "s left" not in log.text.splitlines()[3]
    # a terminal: one line rewritten in place, a bar of the simulated time, a
    # newline once every cell is decided
    tty = _Stream(True)
    show = stderr_progress(10, 5.0, stream=tty)
    show(2.5, 9, counts, 1.0)
    show(5.0, 0, np.array([0, 0, 10, 0, 0]), 2.0)
    assert tty.text.count("\r") == 2 and tty.text.endswith("\n")
    assert "[##########----------]" in tty.text and "[####################]" in tty.text


def test_block_policy():
    # The block sizes are multiples of 8 and at most the cells (rounded up); the
    # pick is checked against dealing the blocks round the devices one by one and
    # costing each device's calls at its block's lanes plus the fixed overhead.
    assert block_sizes(2560, 256, 2) == (256, 160, 32)
    assert block_sizes(384, 256, 2) == (256, 32)  # fewer than MID_BLOCK_FROM blocks
    assert block_sizes(256, 256, 2) == (32,)  # four small blocks per device hold it
    assert block_sizes(54, 256, 2) == (8,)
    assert block_sizes(54, 256, 1) == (56, 8)
    assert block_sizes(5, 256, 2) == (8,)
    for n in (2560, 700, 100, 40, 9):
        assert all(b % 8 == 0 and b <= -(-n // 8) * 8 for b in block_sizes(n, 256, 1))
    over = BLOCK_OVERHEAD_LANES

    def dealt(k, b, n_dev):
        calls = [0] * n_dev
        for i in range(-(-k // b)):
            calls[i % n_dev] += 1
        return max(calls) * (b + over)

    sizes = block_sizes(2560, 256, 2)
    for n_dev in (1, 2, 3):
        for k in range(1, 700):
            best = min(dealt(k, b, n_dev) for b in sizes)
            assert dealt(k, pick_block(k, sizes, n_dev), n_dev) == best, (k, n_dev)
    # two sizes: big blocks while more than four small blocks per device run
    two = block_sizes(384, 256, 2)
    for n_dev in (1, 2):
        for k in range(1, 385):
            assert pick_block(k, two, n_dev) == (256 if k > 4 * 32 * n_dev else 32), k
    # the kneed map's long walkers (290 cells on two devices): one call of 160 on
    # each device, not a full block on one and 34 cells padded to 256 on the other
    assert pick_block(290, sizes, 2) == 160
    assert pick_block(2560, sizes, 2) == 256
    assert pick_block(40, sizes, 2) == 32


def test_early_rule_against_its_closed_form(small_cfg):
    # The rule of an early decision on made-up footfalls, against its statement:
    # within the radius of a target, each of the last distances at most 0.9 times
    # the one before, and the study's test predicted to pass before t_max with
    # twice the footfalls it needs (and one more) to spare. The spread of speeds
    # shrinks by the slowest ratio seen per footfall: from s to eps_c takes
    # ceil(log(eps_c / s) / log(ratio)) footfalls.
    ed = EarlyDecision(small_cfg.model(), small_cfg.options, radius=0.1, steps=3,
                       gait_tol=1e-3, index=np.arange(4), real=np.ones(4, bool))
    eps, t_max = float(small_cfg.options.eps_check), float(small_cfg.options.t_max)
    width = 5
    target = np.zeros((1, width))

    def footfalls(ds):  # the first component at distance d, the others on target
        z = np.zeros((len(ds), width))
        z[:, 0] = ds
        return z

    contracting = footfalls([0.08, 0.04, 0.02, 0.01])  # ratio 0.5 each footfall
    spread = 50 * eps  # 5.6 halvings from eps_c
    pattern = np.array([-1.0, 1.0, -1.0, 1.0, 0.0])
    speeds = 1.0 + spread * pattern / np.std(pattern)
    period = 0.5
    recent = np.stack([np.ones(5), np.full(5, period), speeds], -1)
    need = np.ceil(np.log(eps / np.std(speeds)) / np.log(0.5))
    assert need == 6
    t_last = t_max - (2 * need + 1) * period  # the latest footfall it may be decided at
    z = np.stack([contracting, contracting, footfalls([0.08, 0.075, 0.07, 0.065]),
                  footfalls([0.4, 0.2, 0.15, 0.11])])
    t_sec = np.array([t_last, t_last + 0.01, t_last, t_last])
    ok, d = ed.verdict(z, target, np.stack([recent] * 4), t_sec)
    np.testing.assert_allclose(d[0, 0], [0.08, 0.04, 0.02, 0.01])
    # decided; too late for the study's test to pass in time; contracting too
    # slowly (ratio 0.94); beyond the radius (0.11)
    assert ok[:, 0].tolist() == [True, False, False, False]
    # a more generous spare needs more time
    ok3, _ = ed.verdict(z[:1], target, recent[None], t_sec[:1], spare=3.0)
    assert not ok3[0, 0]
