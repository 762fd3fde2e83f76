"""The command line: simulate output, bundled configs and bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxwalk import main

CONFIG = "configs/compass.toml"


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_json(capsys, tmp_path):
    out_file = tmp_path / "gait.npz"
    code, out, err = run(capsys, "simulate", CONFIG, "--json", "--out", str(out_file))
    assert code == 0
    summary = json.loads(out)  # stdout is exactly one JSON object
    assert summary["walker"] == "compass" and summary["outcome"] == "periodic"
    assert set(summary["gait"]) == {"step_length", "step_period", "speed"}
    assert len(summary["section_state"]) == 8
    assert all(set(s) == {"length", "period", "speed", "marks"} for s in summary["steps"])
    # the compass walker marks its trailing foot's foot-off: inside each step
    assert all(set(s["marks"]) == {"foot_off"} and 0 < s["marks"]["foot_off"] < s["period"]
               for s in summary["steps"]), summary["steps"]
    assert summary["reason_detail"] == ""  # periodic: nothing to name
    assert "compiling" in err  # logs went to stderr
    with np.load(out_file) as f:
        meta = json.loads(str(f["meta_json"]))
        assert meta["kind"] == "jaxwalk.simulate"
        assert int(f["n_steps"]) == len(summary["steps"])
    assert [p.name for p in tmp_path.iterdir()] == ["gait.npz"]  # no temporary left


def test_simulate_table_and_bundled_config(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the bundled config is found by name
    code, out, _ = run(capsys, "simulate", "compass", "--set", "integrate.t_max=1.0")
    assert code == 0
    assert "length (m)" in out and "outcome: walking (t_max)" in out


def test_table_iii_case_sets_mass_distribution():
    from jaxwalk import load_config

    for case, (b, rg) in {1: (0.1356, 0.1192), 6: (0.2313, 0.1146)}.items():
        cfg = load_config(CONFIG, [f"params.case={case}"])
        assert (cfg.params["b"], cfg.params["r_g"]) == (b, rg)


def test_keys_lists_every_key(capsys):
    code, out, _ = run(capsys, "keys", "compass")
    assert code == 0
    for key in ("params.rho", "contact.k_c", "ground.slope_deg", "initial.theta_h",
                "integrate.dt_max", "events.phase_timeout", "periodicity.eps",
                "output.n_save", "grid.omega_left_leg", "cellmap.chunk_steps"):
        assert key in out
    assert out.split()[:4] == ["KEY", "DEFAULT", "UNIT", "MEANING"]  # a header row


BAD = [
    (["--set", "params.foo=1"], "params.foo"),
    (["--set", "params.m='heavy'"], "params.m"),
    (["--set", "params.m=-5"], "params.m"),
    (["--set", "params.l=-0.4"], "params.l"),
    (["--set", "params.rho=0.5"], "params.rho"),
    (["--set", "contact.mu_d=0.6"], "contact.mu_d"),
    (["--set", "contact.v_d=0.01"], "contact.v_d"),
    (["--set", "contact.k_c=0"], "contact.k_c"),
    (["--set", "periodicity.n_check=1.5"], "periodicity.n_check"),
    (["--set", "integrate.solver='euler'"], "integrate.solver"),
    (["--set", "walker.type='biped'"], "walker.type"),
    (["--set", "nonsense.key=1"], "nonsense"),
    (["--set", "params.case=9"], "params.case"),
    (["--set", "noequals"], "noequals"),
    (["--set", "cellmap.chunk_time=0.5"], "replaced by cellmap.chunk_steps"),
]


@pytest.mark.parametrize("extra,key", BAD)
def test_bad_values_exit_2_with_one_line(capsys, tmp_path, extra, key):
    out_file = tmp_path / "r.npz"
    code, out, err = run(capsys, "simulate", CONFIG, "--out", str(out_file), *extra)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxwalk: error:"), err
    assert key in lines[0]
    assert "Traceback" not in err and out == ""
    assert not any(tmp_path.iterdir())  # nothing written


def write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return str(p)


def test_missing_required_value(capsys, tmp_path):
    src = open(CONFIG).read().replace("k_c = 9.3920e5", "")
    code, _, err = run(capsys, "simulate", write(tmp_path, src))
    assert code == 2 and "contact.k_c: missing required value" in err


@pytest.mark.parametrize("text,word", [("[walker\ntype=", "not valid TOML"),
                                       ("[params]\nl = 1\n", "walker.type")])
def test_broken_files(capsys, tmp_path, text, word):
    code, _, err = run(capsys, "simulate", write(tmp_path, text))
    assert code == 2 and word in err and len(err.strip().splitlines()) == 1


def test_missing_file_and_unwritable_output(capsys, tmp_path):
    code, _, err = run(capsys, "simulate", str(tmp_path / "nope.toml"))
    assert code == 2 and "no such file" in err
    code, _, err = run(capsys, "simulate", CONFIG, "--out", str(tmp_path / "no" / "r.npz"))
    assert code == 2 and "does not exist" in err


def test_broken_config_bytes(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'[walker]\ntype = "\xff\xfe"\n')
    code, _, err = run(capsys, "simulate", str(bad))
    assert code == 2 and "not UTF-8" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("command,out,word", [
    ("simulate", "{file}/r.npz", "is a file, not a folder"),
    ("simulate", "{dir}", "is a folder"),
    ("plot", "{file}/r.png", "is a file, not a folder"),
    ("plot", "{dir}", "is a folder"),
    ("plot", "{dir}/no/r.png", "does not exist"),
    ("cellmap", "{file}", "is a file, not a folder"),
    ("cellmap", "{file}/run", "is a file"),
])
def test_bad_output_paths_fail_before_any_work(capsys, tmp_path, command, out, word):
    # Checked before the config is walked or a program compiled: one line, exit 2,
    # and nothing on stderr but that line (no "compiling" or "walking" log).
    f = tmp_path / "a_file"
    f.write_text("")
    path = out.format(file=f, dir=tmp_path)
    args = ["plot", "stick", CONFIG] if command == "plot" else [command, CONFIG]
    code, _, err = run(capsys, *args, "--out", path)
    assert code == 2 and word in err, err
    assert err.strip().splitlines() == [err.strip()] and err.startswith("jaxwalk: error:")


def test_second_run_compiles_nothing(compass_walk):
    # Every command reports its compilation apart from its run; with the compile
    # cache of the first run (the tests' own, which already holds its rollout
    # program: the session's compass walk compiled it), the second compiles no
    # program at all.
    env = dict(os.environ, JAXWALK_CPU_DEVICES="1")
    lines = []
    for _ in range(2):
        p = subprocess.run([sys.executable, "-m", "jaxwalk", "simulate", CONFIG, "--set",
                            "integrate.t_max=0.3"], capture_output=True, text=True, env=env)
        assert p.returncode == 0, p.stderr
        lines.append([ln for ln in p.stderr.splitlines() if "program(s) in" in ln])
    assert len(lines[0]) == 1 and len(lines[1]) == 1
    assert lines[1][0].startswith("jaxwalk: the whole command compiled 0 program(s)"), lines[1]
    assert int(lines[1][0].split("loaded ")[1].split()[0]) > 0  # all from the cache
    # and traces nothing it traced before: the rollout's program read, none written
    assert lines[1][0].endswith("traced program(s) read from its traced/ folder, 0 "
                                "written)"), lines[1]
    assert int(lines[1][0].split("cache (")[1].split()[0]) >= 1


def test_configure_sets_up_jax(tmp_path):
    # In a fresh process: float64, the CPU devices asked for, the compile cache,
    # XLA's CPU options (added to XLA_FLAGS) and its CPU threads (PJRT_NPROC,
    # which XLA reads as its backend starts); a value the user gave is kept.
    cache = str(tmp_path / "cache")
    code = (f"import jaxwalk as jw; jw.configure(cpu_devices=3, cache_dir={cache!r}, "
            "cpu_threads=1); import jax, os; print(jax.config.jax_enable_x64, "
            "len(jax.devices()), jax.config.jax_compilation_cache_dir, "
            "os.environ.get('PJRT_NPROC'), os.environ.get('XLA_FLAGS'))")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PJRT_NPROC")}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=env)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["True", "3", str(tmp_path / "cache"), "1",
                                "--xla_cpu_use_fusion_emitters=false"]
    mine = "--xla_cpu_use_fusion_emitters=true"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(env, XLA_FLAGS=mine, PJRT_NPROC="2"))
    assert p.returncode == 0, p.stderr
    assert p.stdout.split()[-2:] == ["2", mine]
    import jaxwalk as jw

    # the studies are public names
    assert all(callable(getattr(jw, n)) for n in ("robustness", "sweep", "config_report",
                                                   "cellmap_report", "configure"))


@pytest.mark.parametrize("name, value", [("JAXWALK_CPU_THREADS", "two"),
                                         ("JAXWALK_CPU_DEVICES", "0")])
def test_bad_device_settings_are_one_line(monkeypatch, capsys, name, value):
    # before any work: the variable, its value and what is allowed
    monkeypatch.setenv(name, value)
    assert main(["simulate", CONFIG, "--set", "integrate.t_max=0.01"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert f"{name}={value!r}" in err and f"whole number in 1..{4 * os.cpu_count()}" in err


@pytest.mark.parametrize("name, value", [("JAXWALK_JOIN_TIMEOUT", "soon"),
                                         ("JAXWALK_STALL_TIMEOUT", "-5")])
def test_bad_timeouts_are_one_line_before_joining(monkeypatch, capsys, name, value):
    # a multi-process run's timeouts are read before it joins the others (no
    # coordinator is reached here: the error comes first)
    monkeypatch.setenv(name, value)
    code = main(["cellmap", CONFIG, "--no-plot", "--coordinator", "127.0.0.1:9",
                 "--num-processes", "2", "--process-id", "1"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert f"{name}={value!r}" in err and "seconds > 0" in err


def test_an_xla_option_this_jaxlib_does_not_know_is_left_out(monkeypatch):
    # XLA stops the program on an unknown flag in XLA_FLAGS: such an option is
    # never added (nothing starts a backend here: only the variable is read).
    from jaxwalk.internal import use_cpu_compiler_options

    monkeypatch.delenv("XLA_FLAGS", raising=False)
    options = {"xla_cpu_no_such_option_in_any_jaxlib": "true",
               "xla_cpu_use_fusion_emitters": "false"}
    assert use_cpu_compiler_options(options) == ["--xla_cpu_use_fusion_emitters=false"]
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=false"
    assert use_cpu_compiler_options(options) == []  # named already: kept


def test_console_script_exit_status():
    env = dict(os.environ, JAXWALK_CPU_DEVICES="1")
    p = subprocess.run([sys.executable, "-m", "jaxwalk", "simulate", CONFIG, "--set",
                        "params.m=-1"], capture_output=True, text=True, env=env)
    assert p.returncode == 2
    assert p.stderr.strip() == "jaxwalk: error: params.m = -1.0: must be > 0"


@pytest.mark.parametrize("argv", [
    ["simulate", "configs/kneed.toml", "--set", "params.k_stop=1"],  # the lock check
    ["cellmap", "compass", "--set", "grid.theta_h.count=0"],  # the grid
    ["robustness", "flatfoot", "--set", "contact.mu_d=0.9"],  # a cross check
    ["simulate", "compass", "--out", "no_such_folder/x.npz"],  # an output path
])
def test_errors_answer_before_jax_is_imported(argv):
    # A fresh interpreter: the error comes out, one line, status 2, and JAX was
    # never imported (it is what makes a command start slowly).
    code = ("import sys; from jaxwalk import main; s = main(sys.argv[1:]); "
            "print('jax' in sys.modules); sys.exit(s)")
    p = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True,
                       text=True)
    assert p.returncode == 2, p.stderr
    assert p.stdout.strip() == "False"
    assert p.stderr.count("\n") == 1 and p.stderr.startswith("jaxwalk: error: ")


def test_output_cut_short_by_its_reader_is_no_error():
    # `jaxwalk keys kneed | head -1` whose reader has gone before the table is
    # written: the pipe is closed at once
    p = subprocess.Popen([sys.executable, "-m", "jaxwalk", "keys", "kneed"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    p.stdout.close()
    assert p.wait(timeout=60) == 0
    assert p.stderr.read() == ""


def test_version_and_bundled_names(capsys):
    import jaxwalk

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == \
        f"jaxwalk {jaxwalk.__version__}"
    assert main(["simulate", "no_such_walker"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bundled: " in err
    for name in ("compass", "flatfoot", "kneed", "kneed_walking"):
        assert name in err.split("bundled: ")[1].strip().split(", ")
