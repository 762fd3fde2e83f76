"""Multi-process runs, checkpoints and resume: a 2-process cell map on loopback
equals a 1-process one; a run killed with SIGKILL resumes to the same results bit
for bit; a changed config is refused; a process that dies ends the others, and
the run resumes from what both saved.

The runs are real `python -m jaxwalk` processes, against a reference mapped
in the test process itself (on its two CPU devices: the same results bit for
bit, whatever the devices). They load the programs that run compiled from the
test session's persistent compilation cache instead of compiling their own.
The grid is small (32 compass cells, the last decided at about 5 s simulated)
so that each run takes seconds. Its first cell is the config's
initial state, which lies on the stable gait: it is periodic on any machine,
whatever the cells at basin boundaries do there (XLA compiles for the host's
instruction set, so those may decide differently on another CPU; every check
below compares runs on one machine).
"""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import COMPASS_COARSE

from jaxwalk import main

CONFIG = "configs/compass.toml"
# Blocks of 16 cells: the 16 cells of each of two processes make one block, as the
# 32 of one process make two (one on each of its devices in the reference), so
# every run here calls the programs the reference compiled (and loads them from
# the shared cache instead of compiling its own).
# On the coarser step cap (tests/helpers.py): the comparisons below are between
# runs of one config.
GRID = ["--set", "grid.theta_h={lo=0.51049, hi=0.7, count=2}",
        "--set", "grid.omega_right_leg={lo=-2.30649, hi=-0.5, count=4}",
        "--set", "grid.omega_left_leg={lo=-1.99915, hi=1.0, count=4}",
        "--set", COMPASS_COARSE, "--set", "cellmap.block=16", "--no-plot"]
# Every bound below is generous for this 2-core machine under load: a run of
# this grid takes 10..40 s including compilation; a hang would take forever.
RUN_S = 240

pytestmark = pytest.mark.distributed


def _port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def env():
    e = dict(os.environ)
    e.update(JAXWALK_CPU_DEVICES="1", JAXWALK_STALL_TIMEOUT="10",
             JAXWALK_JOIN_TIMEOUT="120")
    return e  # and the session's JAXWALK_CACHE_DIR (tests/conftest.py)


def _start(args, env, log):
    return subprocess.Popen([sys.executable, "-m", "jaxwalk", *args], env=env,
                            stdout=subprocess.PIPE, stderr=open(log, "w"), text=True)


def _arrays(folder):
    with np.load(os.path.join(folder, "results.npz")) as f:
        return {k: f[k] for k in f.files if k != "meta_json"}


def _same(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].shape == b[k].shape, k
        assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The grid mapped by one uninterrupted single-process run (this process, two
    devices: a block of 16 cells on each)."""
    out = str(tmp_path_factory.mktemp("one") / "run")
    assert main(["cellmap", CONFIG, *GRID, "--out", out]) == 0
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert len(summary["gaits"]) >= 1
    # the grid exercises a gait: its first cell starts on the stable gait
    with np.load(os.path.join(out, "results.npz")) as f:
        assert str(f["outcome_names"][f["outcome"].reshape(-1)[0]]) == "periodic"
    man = json.load(open(os.path.join(out, "run.json")))["runs"]["cellmap"]
    assert man["status"] == "complete" and not os.path.exists(os.path.join(out, "checkpoint"))
    return out


def _two(args, env, tmp_path, name):
    addr = f"127.0.0.1:{_port()}"
    return [_start([*args, "--coordinator", addr, "--num-processes", "2", "--process-id",
                    str(i)], env, tmp_path / f"{name}{i}.log") for i in (0, 1)]


def test_two_processes_equal_one(reference, env, tmp_path):
    out = str(tmp_path / "two")
    procs = _two(["cellmap", CONFIG, *GRID, "--out", out, "--json"], env, tmp_path, "p")
    codes = [p.wait(RUN_S) for p in procs]
    assert codes == [0, 0], [open(tmp_path / f"p{i}.log").read()[-2000:] for i in (0, 1)]
    summary = json.loads(procs[0].stdout.read())
    assert procs[1].stdout.read() == ""  # process 0 alone reports
    assert "on 2 processes" in open(tmp_path / "p1.log").read()
    # each process loads the rollout programs that the reference (one process,
    # two devices) compiled, instead of compiling them again: measured 16 and 17
    # programs loaded; 0 and 1 (everything compiled again) when the cache keyed
    # a CPU program by the process its device belongs to
    for i in (0, 1):
        (loaded,) = re.findall(r"loaded (\d+) from the compile cache",
                               open(tmp_path / f"p{i}.log").read())
        assert int(loaded) >= 10, (i, loaded)
    _same(_arrays(out), _arrays(reference))
    ref = json.load(open(os.path.join(reference, "summary.json")))
    assert summary["outcomes"] == ref["outcomes"] and summary["gaits"] == ref["gaits"]


def test_sigkill_resume_is_bit_identical(reference, env, tmp_path, capsys):
    out = str(tmp_path / "killed")
    p = _start(["cellmap", CONFIG, *GRID, "--out", out], env, tmp_path / "k.log")
    part = os.path.join(out, "checkpoint", "part-0.0.npz")  # chunk 2 written
    t0 = time.monotonic()
    while not os.path.exists(part):
        assert p.poll() is None, open(tmp_path / "k.log").read()
        assert time.monotonic() - t0 < RUN_S
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait(30)
    assert not os.path.exists(os.path.join(out, "results.npz"))
    # a fresh run may not overwrite the unfinished one (here, in this process)
    capsys.readouterr()
    assert main(["cellmap", CONFIG, *GRID, "--out", out]) == 2
    err = capsys.readouterr().err
    assert "--resume" in err and err.count("\n") == 1
    # the newest checkpoint cut short (a disk that failed mid-write): the resume
    # says so and carries on from the one before
    chunks = {}
    for name in os.listdir(os.path.join(out, "checkpoint")):
        with np.load(os.path.join(out, "checkpoint", name)) as f:
            chunks[json.loads(str(f["meta_json"]))["chunk"]] = name
    assert len(chunks) == 2  # the chunk before the last is kept while the last is written
    newest = os.path.join(out, "checkpoint", chunks[max(chunks)])
    with open(newest, "r+b") as f:
        f.truncate(os.path.getsize(newest) // 2)
    # resume from the folder alone (the config comes from the run's record), in
    # this process: two devices carry on what one began
    assert main(["cellmap", "--resume", out, "--no-plot"]) == 0
    err = capsys.readouterr().err
    assert f"{chunks[max(chunks)]}: an unreadable checkpoint" in err
    # it resumed (a run that restarted from the grid would give the same bits)
    assert f"resuming after chunk {min(chunks)} (t = " in err and min(chunks) >= 1
    assert "took over the lock" in err  # the killed run's
    _same(_arrays(out), _arrays(reference))
    assert json.load(open(os.path.join(out, "run.json")))["runs"]["cellmap"]["status"] == "complete"
    assert not [f for f in os.listdir(out) if f.endswith(".part")]


def test_resume_with_changed_config_is_refused(reference, capsys, tmp_path):
    assert main(["cellmap", CONFIG, *GRID, "--set", "cellmap.chunk_steps=1000",
                 "--resume", reference]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cellmap.chunk_steps = 1000 here, 2500 in the run" in err
    # the grid too: a different config, whatever key
    assert main(["cellmap", CONFIG, "--set", "cellmap.block=16", "--resume", reference]) == 2
    assert "grid.omega_right_leg.count = 8 here, 4 in the run" in capsys.readouterr().err
    # the options that fix the result, and the versions, too
    assert main(["cellmap", CONFIG, *GRID, "--first", "--resume", reference]) == 2
    assert "first = True here, False in the run" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    man = json.load(open(os.path.join(reference, "run.json")))
    man["runs"]["cellmap"]["versions"]["jax"] = "0.0.1"
    (other / "run.json").write_text(json.dumps(man))
    assert main(["cellmap", "--resume", str(other)]) == 2
    err = capsys.readouterr().err
    assert "made by other versions" in err and "'0.0.1' in the run" in err
    # the same config resumes a complete run to its results, untouched
    before = os.stat(os.path.join(reference, "results.npz")).st_mtime_ns
    assert main(["cellmap", CONFIG, *GRID, "--resume", reference, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cells"] == 32
    assert os.stat(os.path.join(reference, "results.npz")).st_mtime_ns == before


@pytest.mark.parametrize("victim", [1, 0])
def test_dead_process_stops_the_others(env, tmp_path, victim, request, capsys):
    """Killing process 1 fails process 0's next collective (one line, status 3);
    killing process 0, the coordinator, makes JAX's runtime end process 1 (its
    own line: another task died). Either way within a bounded time. Process 1
    is killed after both have saved a chunk: the folder then resumes (here, one
    process on two devices) to the uninterrupted run's results, bit for bit."""
    out = str(tmp_path / "dead")
    procs = _two(["cellmap", CONFIG, *GRID, "--out", out], env, tmp_path, "d")
    log0 = tmp_path / "d0.log"
    ckpt = os.path.join(out, "checkpoint")

    def ready():
        if victim == 0:
            return "cells decided" in open(log0).read()  # both are at work
        parts = os.listdir(ckpt) if os.path.isdir(ckpt) else []
        return all(any(f.startswith(f"part-{i}.") for f in parts) for i in (0, 1))

    t0 = time.monotonic()
    while not ready():
        assert all(p.poll() is None for p in procs), open(log0).read()
        assert time.monotonic() - t0 < RUN_S
        time.sleep(0.05)
    procs[victim].send_signal(signal.SIGKILL)
    t_kill = time.monotonic()
    other = 1 - victim
    code = procs[other].wait(60)  # bounded: a collective fails, or the watchdog fires
    assert time.monotonic() - t_kill < 60
    log = open(tmp_path / f"d{other}.log").read()
    if victim == 1:
        assert code == 3
        assert "another process of the run stopped" in log or "has stopped" in log
    else:
        assert code != 0
        assert ("another task died" in log or "lost the coordinator" in log
                or "another process of the run stopped" in log), log[-3000:]
    assert not os.path.exists(os.path.join(out, "results.npz"))
    if victim == 1:
        capsys.readouterr()
        assert main(["cellmap", "--resume", out, "--no-plot"]) == 0
        err = capsys.readouterr().err
        assert "resuming after chunk " in err, err[-2000:]
        _same(_arrays(out), _arrays(request.getfixturevalue("reference")))


@pytest.mark.parametrize("args, says", [
    (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"],
     "must be HOST:PORT"),
    (["--coordinator", "127.0.0.1:70000", "--num-processes", "2", "--process-id", "0"],
     "port in 1..65535"),
    (["--coordinator", "127.0.0.1:7171", "--num-processes", "2", "--process-id", "2"],
     "--process-id = 2: must be in 0..1"),
    (["--coordinator", "127.0.0.1:7171", "--num-processes", "0", "--process-id", "0"],
     "--num-processes = 0"),
    (["--coordinator", "127.0.0.1:7171"], "needs --num-processes"),
    (["--coordinator", "auto", "--process-id", "1"], "drop --num-processes"),
])
def test_bad_cluster_settings(args, says, tmp_path, capsys):
    assert main(["cellmap", CONFIG, "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err
    assert not os.path.exists(tmp_path / "x")


def test_bad_resume_folders(tmp_path, capsys):
    assert main(["cellmap", "--resume", str(tmp_path)]) == 2
    assert "not a jaxwalk results folder" in capsys.readouterr().err
    (tmp_path / "run.json").write_text("{\"kind\": \"something else\"}")
    assert main(["cellmap", "--resume", str(tmp_path)]) == 2
    assert "not a jaxwalk run manifest" in capsys.readouterr().err
    assert main(["cellmap", "--resume", str(tmp_path / "nowhere")]) == 2
    assert "not a jaxwalk results folder" in capsys.readouterr().err
    assert main(["cellmap", CONFIG, "--out", str(tmp_path / "a"), "--resume",
                 str(tmp_path)]) == 2
    assert "give one of them" in capsys.readouterr().err


def test_environment_variables_are_checked(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("JAX_COORDINATOR_ADDRESS", "127.0.0.1:7171")
    monkeypatch.setenv("JAX_NUM_PROCESSES", "two")
    monkeypatch.setenv("JAX_PROCESS_ID", "0")
    assert main(["cellmap", CONFIG, "--out", str(tmp_path / "x")]) == 2
    assert "JAX_NUM_PROCESSES = 'two'" in capsys.readouterr().err


def test_unreachable_coordinator_is_one_line(env, tmp_path):
    e = dict(env, JAXWALK_JOIN_TIMEOUT="2")
    r = subprocess.run([sys.executable, "-m", "jaxwalk", "cellmap", CONFIG, "--out",
                        str(tmp_path / "x"), "--coordinator", f"127.0.0.1:{_port()}",
                        "--num-processes", "2", "--process-id", "1"], env=e,
                       capture_output=True, text=True, timeout=RUN_S)
    assert r.returncode == 3 and "no coordinator at" in r.stderr


def test_a_two_process_sweep_equals_this_process(env, tmp_path, capsys):
    """Two values, one on each of two processes (start = "config": each walks
    from the config's state), against the same sweep in this process: the same
    points to the last bit (the slow test below adds a kill and a resume, and a
    third value)."""
    sets = ["--set", "sweep.values=[4,3]", "--set", 'sweep.start="config"']
    procs = _two(["sweep", CONFIG, *sets, "--json", "--out", str(tmp_path / "two")], env,
                 tmp_path, "w")
    assert main(["sweep", CONFIG, *sets, "--json", "--out", str(tmp_path / "one")]) == 0
    one = json.loads(capsys.readouterr().out)
    assert [q.wait(RUN_S) for q in procs] == [0, 0]
    two = json.loads(procs[0].stdout.read())
    assert [p["value"] for p in two["points"]] == [4, 3]
    assert all(p["outcome"] == "periodic" for p in two["points"])
    assert two["points"] == one["points"]


@pytest.mark.slow
def test_sweep_resume_and_two_processes(env, tmp_path):
    """A sweep killed after its first value resumes to the uninterrupted points;
    a 2-process sweep (start = "config") equals a 1-process one."""
    sets = ["--set", "sweep.values=[4,3,2]"]

    def run(args, name):
        r = subprocess.run([sys.executable, "-m", "jaxwalk", "sweep", CONFIG, *sets,
                            "--json", *args], env=env, capture_output=True, text=True,
                           timeout=RUN_S * 2)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    whole = run(["--out", str(tmp_path / "whole")], "whole")
    out = str(tmp_path / "killed")
    p = _start(["sweep", CONFIG, *sets, "--out", out], env, tmp_path / "s.log")
    record = os.path.join(out, "checkpoint", "record-0.json")
    while not os.path.exists(record):
        assert p.poll() is None, open(tmp_path / "s.log").read()
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait(30)
    r = subprocess.run([sys.executable, "-m", "jaxwalk", "sweep", "--resume", out, "--json"],
                       env=env, capture_output=True, text=True, timeout=RUN_S * 2)
    assert r.returncode == 0, r.stderr
    assert "resuming with 1 of the 3 values finished" in r.stderr
    assert json.loads(r.stdout)["points"] == whole["points"]

    sets += ["--set", 'sweep.start="config"']
    one = run(["--out", str(tmp_path / "one")], "one")
    procs = _two(["sweep", CONFIG, *sets, "--json", "--out", str(tmp_path / "two")], env,
                 tmp_path, "w")
    assert [q.wait(RUN_S * 2) for q in procs] == [0, 0]
    assert json.loads(procs[0].stdout.read())["points"] == one["points"]
