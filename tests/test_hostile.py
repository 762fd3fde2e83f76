"""Bad input, as a hostile user gives it: each ends in one line on stderr naming
what was wrong and what is allowed, exit status 2, and nothing written or
replaced; results folders keep their identity (one config each, a lock while a
command writes, checkpoints that belong to their run). The table grows with
every defect found: add the input that broke, and what the answer must say.

Nothing here rolls a walker out: every refusal comes before any work (most
before JAX is imported, which `test_refused_before_jax` checks in a fresh
process), so the file takes seconds.
"""

import json
import os
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import jaxwalk as jw
from jaxwalk import main
from jaxwalk.internal import (
    RunFolder,
    check_memory,
    check_xla_flags,
    config_hash,
    write_npz,
)

CONFIG = "configs/compass.toml"
TINY = ["--set", "grid.theta_h={lo=0.5,hi=0.5,count=1}",
        "--set", "grid.omega_right_leg={lo=-1,hi=-1,count=1}",
        "--set", "grid.omega_left_leg={lo=0,hi=0,count=2}"]
LONG = "a" * 100_000


def _run(capsys, *argv):
    capsys.readouterr()
    code = main(list(argv))
    return code, capsys.readouterr().err


def _one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxwalk: error:"), err[-2000:]
    assert len(lines[0]) < 1000, lines[0][:300]  # nothing echoed in full
    return lines[0]


# -- the table: argv -> what the one line must say ---------------------------------

TABLE = [
    # numeric options (before JAX)
    (["refine", CONFIG, "--iterations", "0"], "--iterations = 0: must be in 1..50"),
    (["plot", "animate", CONFIG, "--fps", "-3"], "--fps -3: must be a number > 0"),
    (["plot", "animate", CONFIG, "--speed", "nan"], "--speed nan: must be a number > 0"),
    (["continue", CONFIG, "--param", "slope_deg", "--to", "3", "--step", "-1"],
     "--step -1.0: must be in [0.001, 0.3]"),
    (["continue", CONFIG, "--param", "slope_deg", "--to", "3", "--max-points", "0"],
     "--max-points 0: must be >= 1"),
    (["continue", CONFIG, "--param", "slope_deg", "--to", "3", "--from-state"],
     "--from-state needs the full state initial.q and initial.qd"),
    (["continue", CONFIG, "--param", "slope_deg", "--to", "3", "--from-state",
      "--method", "study"], "--from-state: only with --method arclength"),
    (["plot", "stick", CONFIG, "--out", "x.zzz"], "the stick plot is written as .png"),
    (["plot", "animate", CONFIG, "--out", "x.png"], "the animate plot is written as .gif"),
    # configs that are not config files
    (["simulate", "/dev/zero"], "not a regular file (a device, FIFO or socket)"),
    (["simulate", "."], "`jaxwalk simulate` reads a config"),
    (["robustness", "."], "`jaxwalk robustness` reads a config"),
    # what a user types, echoed cut short
    (["simulate", CONFIG, "--set", f"{LONG}=1"], "the key must be section.key"),
    (["simulate", CONFIG, "--set", f"integrate.{LONG}=1"], "unknown key; allowed: atol"),
    (["simulate", CONFIG, "--set", f"{LONG}.b=1"], "unknown section; allowed:"),
    (["simulate", CONFIG, "--set", f"params.m={'1' * 5000}"], "Exceeds the limit"),
    (["simulate", CONFIG, "--set", f"params.m='{LONG}'"], "params.m = "),
    (["simulate", CONFIG, "--set", "params.m=" + "[" * 100_000], "nested too deeply"),
    (["cellmap", CONFIG, "--set", f"grid.{LONG}={{lo=1,hi=2,count=2}}"],
     "not a variable of the compass walker"),
    # grids the machine cannot hold, refused before they are built
    (["cellmap", CONFIG, "--set", "grid.theta_h={lo=0.4,hi=0.5,count=10000000}"],
     "more than cellmap.max_cells = 1000000"),
    (["cellmap", CONFIG, "--set", "grid.theta_h={lo=0.4,hi=0.5,count=10000000000000}"],
     "10000000000000 cells (up to grid.theta_h)"),
]


@pytest.mark.parametrize("argv, says", TABLE, ids=[" ".join(a)[:60] for a, _ in TABLE])
def test_bad_input_is_one_line(argv, says, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    code, err = _run(capsys, *argv, *(["--out", str(tmp_path / "out")]
                                      if argv[0] in ("cellmap", "continue") else []))
    assert code == 2 and says in _one_line(err), err[:500]
    assert not (tmp_path / "out").exists()  # nothing made


def test_refused_before_jax(tmp_path):
    """The cheap refusals answer without importing JAX (a fresh process)."""
    fifo = tmp_path / "c.toml"
    os.mkfifo(fifo)  # a FIFO as the config would hang a reader
    big = tmp_path / "big.toml"
    big.write_text("#" * (5 << 20))
    loop = tmp_path / "loop.toml"
    loop.symlink_to(loop)
    script = textwrap.dedent(f"""
        import sys
        from jaxwalk import main
        codes = [main(a) for a in ([
            "simulate", {str(fifo)!r}], ["simulate", {str(big)!r}], ["simulate", {str(loop)!r}],
            ["plot", "animate", "compass", "--fps", "-3"], ["refine", "compass",
            "--iterations", "0"], ["simulate", "compass", "--out", "/dev/null"])]
        print(codes, "jax" in sys.modules)
    """)
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=60, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert p.stdout.split() == ["[2,", "2,", "2,", "2,", "2,", "2]", "False"], p.stderr
    err = p.stderr.splitlines()
    assert len(err) == 6
    assert "not a regular file" in err[0] and "more than a config's" in err[1]
    assert "symbolic link that cannot be followed" in err[2]
    assert "--out /dev/null: a device, not a regular file or folder" in err[5]


# -- paths that are not files: refused in every case, even with --force ----------

@pytest.mark.parametrize("command", ["simulate", "plot", "cellmap"])
def test_fifo_and_dangling_link_as_out(command, capsys, tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    head = ["plot", "stick", CONFIG] if command == "plot" else [command, CONFIG]
    for out, says in ((fifo, "a FIFO, not a regular file or folder"),
                      (dangling, "a symbolic link to nothing")):
        code, err = _run(capsys, *head, "--out", str(out), "--force")
        assert code == 2 and says in _one_line(err)
    assert (tmp_path / "fifo").is_fifo() and not os.path.exists(tmp_path / "nowhere")


def test_atomic_write_refuses_what_is_not_a_file_and_names_a_full_disk(tmp_path,
                                                                        monkeypatch):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match="exists and is not a regular file"):
        write_npz(str(fifo), {"a": np.zeros(2)})
    assert fifo.is_fifo()

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", full)
    target = tmp_path / "r.npz"
    with pytest.raises(OSError, match=f"{target}: could not be written .No space left"):
        write_npz(str(target), {"a": np.zeros(2)})
    assert os.listdir(tmp_path) == ["fifo"]  # no temporary left behind


# -- a folder's identity --------------------------------------------------------

def _cfg(*sets):
    return jw.load_config(CONFIG, [s for s in sets])


def _folder_of(path, cfg, command="cellmap", files=(), status="complete", key=None,
               shape=(6, 8, 8)):
    """A results folder as a finished (or killed) run leaves it, made without
    running one."""
    run = RunFolder(str(path), command, cfg.raw, {"first": False} if command == "cellmap"
                    else {}, key=key, shape=shape if command == "cellmap" else None)
    run.check_fresh()
    run.begin(1)
    for f in files:
        (path / f).write_text("x")
    if status == "complete":
        run.complete([str(path / f) for f in files])
    return run


def test_another_configs_folder_is_refused_then_forced(capsys, tmp_path):
    out = tmp_path / "sweep"
    _folder_of(out, _cfg("ground.slope_deg=3.0"), "sweep", ["sweep_m.json", "sweep_m.csv"],
               key="sweep_m")
    (out / "notes.txt").write_text("mine")
    before = (out / "run.json").read_text()
    for argv in (["cellmap", CONFIG], ["continue", CONFIG, "--param", "slope_deg",
                                      "--to", "2.1"]):
        code, err = _run(capsys, *argv, "--out", str(out))
        line = _one_line(err)
        assert code == 2 and "holds the `jaxwalk sweep` results of another config" in line
        assert "ground.slope_deg = 2.05 here, 3.0 in the run" in line and "--force" in line
    assert (out / "run.json").read_text() == before
    # --force: the old manifest's files go, and nothing else
    run = RunFolder(str(out), "cellmap", _cfg(*TINY[1::2]).raw, {"first": False},
                    shape=(1, 1, 2))
    run.check_fresh(force=True)
    run.begin(1)
    assert sorted(os.listdir(out)) == ["notes.txt", "run.json"]
    man = json.loads((out / "run.json").read_text())
    assert list(man["runs"]) == ["cellmap"] and man["runs"]["cellmap"]["status"] == "running"


def test_commands_of_one_config_share_its_folder(tmp_path):
    """A cell map and a sweep of one config live side by side; a fresh sweep may
    not clear the checkpoints of the killed cell map beside it."""
    out = tmp_path / "c"
    cm = _folder_of(out, _cfg(), files=["results.npz"], status="running")
    cm.save_part(0, 1, {"s0": np.zeros(2)}, {"processes": 1})
    sweep = RunFolder(str(out), "sweep", _cfg().raw, {}, key="sweep_m")
    with pytest.raises(jw.ConfigError, match="unfinished `jaxwalk cellmap` run, whose "
                                             "checkpoints this run would replace"):
        sweep.check_fresh()
    cm.complete([str(out / "results.npz")])
    sweep.check_fresh()
    sweep.begin(1)
    sweep.complete([])
    man = json.loads((out / "run.json").read_text())
    assert sorted(man["runs"]) == ["cellmap", "sweep_m"]
    assert man["runs"]["cellmap"]["files"] == ["results.npz"]


def test_stray_results_and_other_commands_files_are_not_replaced(capsys, tmp_path):
    out = tmp_path / "old"
    out.mkdir()
    (out / "results.npz").write_text("someone's")
    code, err = _run(capsys, "cellmap", CONFIG, *TINY, "--out", str(out))
    assert code == 2 and "holds results.npz but no run.json" in _one_line(err)
    # a cell map's own file, as simulate's --out; a file of another kind; a picture's
    cm = tmp_path / "cm"
    _folder_of(cm, _cfg(), files=["results.npz", "summary.json", "cellmap_outcome.png"])
    other = tmp_path / "other.npz"
    write_npz(str(other), {"a": np.zeros(1)}, meta={"kind": "jaxwalk.cellmap"})
    for argv, says in (
            (["simulate", CONFIG, "--out", str(cm / "results.npz")],
             "a file of the `jaxwalk cellmap` results in"),
            (["simulate", CONFIG, "--out", str(other)],
             "holds jaxwalk.cellmap, not jaxwalk.simulate results"),
            (["simulate", CONFIG, "--out", str(cm / "summary.json")],
             "a file of the `jaxwalk cellmap` results"),
            (["plot", "cellmap", str(cm), "--out", str(cm / "cellmap_outcome.png")],
             "a file of the `jaxwalk cellmap` results")):
        code, err = _run(capsys, *argv)
        assert code == 2 and says in _one_line(err), err
    assert (cm / "results.npz").read_text() == "x"


def test_simulate_result_of_another_config_is_not_replaced(capsys, tmp_path):
    path = tmp_path / "r.npz"
    write_npz(str(path), {"a": np.zeros(1)},
              meta={"kind": "jaxwalk.simulate", "config": _cfg("params.m=6.0").raw})
    code, err = _run(capsys, "simulate", CONFIG, "--out", str(path))
    assert code == 2 and "params.m = 5.1587 here, 6.0 in the run" in _one_line(err)


# -- the lock ----------------------------------------------------------------------

def test_a_folder_in_use_is_refused(capsys, tmp_path):
    out = tmp_path / "busy"
    holder = RunFolder(str(out), "cellmap", _cfg().raw, {})
    holder.lock()  # this process: alive
    try:
        code, err = _run(capsys, "cellmap", CONFIG, *TINY, "--out", str(out))
        line = _one_line(err)
        assert code == 2 and f"is in use by `jaxwalk cellmap` (process {os.getpid()}" in line
        assert not (out / "run.json").exists()
    finally:
        holder.release()
    assert os.listdir(out) == []


def test_a_dead_process_lock_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "stale"
    out.mkdir()
    (out / ".lock").write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(),
                                           "command": "jaxwalk cellmap", "since": "then"}))
    # a fresh run where the dead one's unfinished run waits: refused, naming it
    _folder_of(out, _cfg(), status="running")
    with pytest.raises(jw.ConfigError, match=f"its process {dead.pid} no longer runs: a "
                                             "stale lock"):
        RunFolder(str(out), "cellmap", _cfg().raw, {"first": False},
                  shape=(6, 8, 8)).check_fresh()
    said = []
    run = RunFolder(str(out), "cellmap", _cfg().raw, {}, log=said.append)
    run.lock()
    assert json.loads((out / ".lock").read_text())["pid"] == os.getpid()
    assert said == [f"{out}: took over the lock of `jaxwalk cellmap` (process {dead.pid}, "
                    "which no longer runs)"]
    run.release()
    # a lock from another host cannot be judged: refused, naming it
    (out / ".lock").write_text(json.dumps({"pid": 1, "host": "elsewhere", "since": "now"}))
    with pytest.raises(jw.ConfigError, match="if that process is gone, remove"):
        RunFolder(str(out), "cellmap", _cfg().raw, {}).lock()


RACE = textwrap.dedent("""
    import os, sys, time
    import jaxwalk as jw
    from jaxwalk.internal import RunFolder
    out, go, t_max = sys.argv[1:]
    cfg = jw.load_config("configs/compass.toml", [f"integrate.t_max={t_max}"])
    run = RunFolder(out, "cellmap", cfg.raw, {"first": False}, shape=(6, 8, 8))
    open(go + "." + t_max, "w").close()  # ready
    while not os.path.exists(go):
        time.sleep(0.001)
    try:
        run.check_fresh()
        run.lock()
        run.check_fresh()
        run.begin(1)
        time.sleep(0.5)  # the run
        open(os.path.join(out, "results.npz"), "w").write(t_max)
        run.complete([os.path.join(out, "results.npz")])
        print("wrote")
    except jw.ConfigError as e:
        print("refused:", e)
    finally:
        run.release()
""")


def test_two_runs_started_at_once_into_one_folder(tmp_path):
    """Two real processes race for one folder (check, then create): one writes,
    the other is refused, whatever the interleaving; the folder holds the
    winner's results under the winner's config."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for k in range(3):
        out, go = tmp_path / f"x{k}", tmp_path / f"go{k}"
        procs = [subprocess.Popen([sys.executable, "-c", RACE, str(out), str(go), t],
                                  stdout=subprocess.PIPE, text=True, cwd=root)
                 for t in ("20.0", "30.0")]
        t0 = time.monotonic()
        while not all(os.path.exists(f"{go}.{t}") for t in ("20.0", "30.0")):
            assert time.monotonic() - t0 < 60 and all(p.poll() is None for p in procs)
            time.sleep(0.01)  # both imported and waiting
        go.write_text("")
        said = [p.communicate(timeout=60)[0].strip() for p in procs]
        assert sorted(s.split()[0] for s in said) == ["refused:", "wrote"], said
        loser = said[1 - [s.split()[0] for s in said].index("wrote")]
        assert "is in use by" in loser or "another config" in loser, loser
        winner = ("20.0", "30.0")[[s.split()[0] for s in said].index("wrote")]
        assert (out / "results.npz").read_text() == winner
        man = json.loads((out / "run.json").read_text())
        assert man["config"]["integrate"]["t_max"] == float(winner)
        assert sorted(os.listdir(out)) == ["results.npz", "run.json"]  # lock released


# -- checkpoints and result files ---------------------------------------------------

def test_a_checkpoint_of_another_run_is_refused(capsys, tmp_path):
    out = tmp_path / "killed"
    cfg = _cfg()
    _folder_of(out, cfg, status="running")
    other = RunFolder(str(out), "cellmap", _cfg("ground.slope_deg=3.0").raw,
                      {"first": False}, shape=(6, 8, 8))
    other.save_part(0, 32, {"s0": np.zeros((3, 2))}, {"processes": 1, "t_reached": 1.0})
    code, err = _run(capsys, "cellmap", "--resume", str(out))
    line = _one_line(err)
    assert code == 2 and "part-0.0.npz: a checkpoint of another run (config_sha256" in line
    # of another grid: the same
    for f in (out / "checkpoint").iterdir():
        f.unlink()
    grid = RunFolder(str(out), "cellmap", cfg.raw, {"first": False}, shape=(18,))
    grid.save_part(0, 1, {"s0": np.zeros((3, 2))}, {"processes": 1})
    code, err = _run(capsys, "cellmap", "--resume", str(out))
    assert code == 2 and "(grid_shape [18], this run's [6, 8, 8])" in _one_line(err)


def test_unreadable_checkpoint_falls_back_to_the_one_before(tmp_path):
    run = RunFolder(str(tmp_path / "r"), "cellmap", _cfg().raw, {}, shape=(2,))
    said = []
    run.log = said.append
    run.begin(1)
    for chunk in (4, 5):
        run.save_part(0, chunk, {"s0": np.full(2, float(chunk))}, {"processes": 1})
    newest = tmp_path / "r" / "checkpoint" / "part-0.1.npz"
    newest.write_bytes(newest.read_bytes()[:100])  # truncated
    chunk, parts = run.load_parts()
    assert chunk == 4 and parts[0]["s0"].tolist() == [4.0, 4.0]
    assert len(said) == 1 and "part-0.1.npz: an unreadable checkpoint" in said[0]
    newest.write_bytes(b"")  # empty: the same
    assert run.load_parts()[0] == 4
    (tmp_path / "r" / "checkpoint" / "part-0.0.npz").write_bytes(b"")  # none left
    assert run.load_parts() is None


@pytest.mark.parametrize("command", ["refine", "report", "plot"])
def test_corrupt_result_files(command, capsys, tmp_path):
    out = tmp_path / "cm"
    out.mkdir()
    head = ["plot", "cellmap"] if command == "plot" else [command]
    (out / "results.npz").write_bytes(b"PK\x03\x04 truncated")
    code, err = _run(capsys, *head, str(out))
    assert code == 2 and f"{out / 'results.npz'}: unreadable" in _one_line(err)
    # whole, but missing what every reader needs (another version's, or cut by hand)
    write_npz(str(out / "results.npz"), {"outcome": np.zeros(2, np.int32)},
              meta={"kind": "jaxwalk.cellmap", "config": _cfg().raw})
    code, err = _run(capsys, *head, str(out))
    assert code == 2 and "not a whole cell map result (no walker, axes, reason" in _one_line(err)
    if command == "plot":
        return  # a picture of the map reads results.npz alone
    arrays = {k: np.zeros(2) for k in ("outcome", "reason", "gait_id", "n_steps",
                                       "step_speed", "gait_speed", "section_state")}
    write_npz(str(out / "results.npz"), arrays, meta={
        "kind": "jaxwalk.cellmap", "config": _cfg().raw, "walker": "compass", "axes": []})
    (out / "summary.json").write_text('{"gaits": [')
    code, err = _run(capsys, *head, str(out))
    assert code == 2 and f"{out / 'summary.json'}: unreadable" in _one_line(err)


# -- the machine's limits -------------------------------------------------------

@pytest.mark.parametrize("name", ["JAXWALK_CPU_DEVICES", "JAXWALK_CPU_THREADS"])
def test_device_and_thread_counts_are_bounded(name, capsys, monkeypatch):
    monkeypatch.setenv(name, "99999999")
    code, err = _run(capsys, "simulate", CONFIG)
    top = 4 * os.cpu_count()
    assert code == 2 and f"must be a whole number in 1..{top}" in _one_line(err)
    with pytest.raises(ValueError, match=f"cpu_devices=99999999: must be a whole number "
                                         f"in 1..{top}"):
        jw.configure(cpu_devices=99999999)


def test_unknown_xla_flag_is_named(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false --bogus=1")
    with pytest.raises(ValueError, match="XLA_FLAGS: '--bogus': not a flag this jaxlib"):
        check_xla_flags()
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
    check_xla_flags()


def test_memory_of_a_grid_is_estimated_before_work(capsys, tmp_path):
    cfg = _cfg()
    need = check_memory(cfg.model(), cfg.options, 100, cfg.walker.n_q)
    assert 100 * 1024 < need < 100 * 1024**2  # a compass cell's state: kilobytes
    with pytest.raises(jw.ConfigError, match=r"10\*\*12|cells need about"):
        check_memory(cfg.model(), cfg.options, 10**12, cfg.walker.n_q)
    code, err = _run(capsys, "cellmap", CONFIG, "--set", "cellmap.max_cells=10000000000000",
                     "--set", "grid.theta_h={lo=0.4,hi=0.5,count=100000000000}",
                     "--out", str(tmp_path / "m"))
    assert code == 2 and "GiB free on this machine" in _one_line(err)
    assert not (tmp_path / "m").exists()


API = [
    (lambda: jw.load_config(None), TypeError, "load_config: path = None: must be a path"),
    (lambda: jw.load_config(3), TypeError, "load_config: path = 3"),
    (lambda: jw.load_config("compass", "params.m=3"), TypeError,
     "must be a list of 'section.key=value' strings"),
    (lambda: _cfg().with_values(3), TypeError, "with_values: 3: must be a dict"),
    (lambda: _cfg().with_values({"slope_deg": "steep"}), jw.ConfigError,
     "with_values: ground.slope_deg = 'steep': must be a number"),
    (lambda: jw.simulate(_cfg().model(), np.zeros(3)), ValueError,
     r"simulate: y0: shape \(3,\); the 4-coordinate walker's state \(q, qd\) has shape \(8,\)"),
    (lambda: jw.batched_rollout(_cfg().model(), np.zeros(8)), ValueError,
     r"batched_rollout: y0s: shape \(8,\)"),
    (lambda: jw.refine(_cfg().model(), _cfg().options, np.zeros(7)), ValueError,
     r"u0: shape \(7,\); wants \(k, 7\)"),
    (lambda: jw.refine(_cfg().model(), _cfg().options, np.zeros((1, 7)), iterations=0),
     ValueError, "iterations = 0: must be an integer >= 1"),
    (lambda: jw.refine(_cfg().model(), _cfg().options, np.full((1, 7), np.nan)),
     ValueError, "every start must be finite"),
]


@pytest.mark.parametrize("call, error, says", API, ids=[s[:40] for _, _, s in API])
def test_python_api_refuses_in_words(call, error, says):
    with pytest.raises(error, match=says):
        call()


def test_config_api_says_the_same(tmp_path):
    with pytest.raises(jw.ConfigError, match="not a regular file"):
        jw.load_config("/dev/zero")
    deep = tmp_path / "deep.toml"
    deep.write_text("[params]\nm = " + "[" * 100_000)
    with pytest.raises(jw.ConfigError, match="nested too deeply"):
        jw.load_config(str(deep))
    with pytest.raises(jw.ConfigError, match="more than cellmap.max_cells"):
        jw.cellmap(_cfg("grid.theta_h={lo=0.4,hi=0.5,count=10000000}"))
    # the digest a folder is known by: of the document's content, whatever its order
    assert config_hash({"a": 1, "b": {"c": 2}}) == config_hash({"b": {"c": 2}, "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})


def test_an_unusable_compile_cache_is_said(tmp_path, caplog):
    # a file where the cache folder should be: one warning naming it, and the
    # command goes on compiling (the backends here are already up: nothing else
    # of configure's changes)
    f = tmp_path / "cache"
    f.write_text("")
    with caplog.at_level("WARNING", logger="jaxwalk"):
        jw.configure(cache_dir=str(f))
    (rec,) = [r for r in caplog.records if r.name == "jaxwalk"]
    assert f"the compile cache {str(f)!r} cannot be used" in rec.getMessage()
    assert "is a file, not a folder" in rec.getMessage()
