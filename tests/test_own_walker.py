"""A walker of the user's own: found by a config's `[walker] type` (a file, a module,
an entry point), checked before any work, recorded so that its results are not
mixed with another version's. The example's physics is checked against an
independent integration in `test_scipy_reference.py`."""

import json
import pathlib
import sys

import pytest

import jaxwalk as jw
from jaxwalk import main

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "torso.py"
CONFIG = ROOT / "examples" / "torso.toml"


def _copy(tmp_path, old=None, new=None, config_edit=None, name="torso.py"):
    """The example walker and its config in `tmp_path`, with `old` replaced by
    `new` in the walker's text (which must hold `old` once)."""
    text = EXAMPLE.read_text()
    if old is not None:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    (tmp_path / name).write_text(text)
    cfg = CONFIG.read_text()
    if config_edit:
        cfg = config_edit(cfg)
    path = tmp_path / "torso.toml"
    path.write_text(cfg)
    return path


def _refused(capsys, cfg, *expected):
    """`jaxwalk simulate cfg` exits 2 with one line naming everything in
    `expected`, before anything compiles."""
    code = main(["simulate", str(cfg)])
    out, err = capsys.readouterr()
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("jaxwalk: error: ")
    for e in expected:
        assert e in lines[0], lines[0]
    assert out == "" and "compiling" not in err


CASES = {
    # the file and the name it binds
    "missing file": (None, None, lambda c: c.replace('"torso.py:TORSO"', '"nofile.py:TORSO"'),
                     ["nofile.py", "no such file"]),
    "missing name": (None, None, lambda c: c.replace("torso.py:TORSO", "torso.py:TORSOX"),
                     ["torso.py:TORSOX", "has no TORSOX (its walkers: TORSO)"]),
    "not a walker": (None, None, lambda c: c.replace("torso.py:TORSO", "torso.py:PARAMS"),
                     ["PARAMS is a dict, not a jaxwalk.Walker"]),
    "file raises": ("import jax.numpy as jnp\n", "import jax.numpy as jnp\n1 / 0\n", None,
                    ["loading", "torso.py", "raised ZeroDivisionError", "line"]),
    # the walker's description
    "no unit": ('"m_t": Param(1.0, "kg",', '"m_t": Param(1.0, "",', None,
                ["walker torso: params.m_t: no unit"]),
    "required value missing": ('"m_t": Param(1.0,', '"m_t": Param(None,',
                               lambda c: c.replace("m_t = 1.0 ", "# m_t "),
                               ["params.m_t: missing required value"]),
    "shipped name": ('name="torso"', 'name="compass"', None,
                     ["named 'compass', the name of a walker jaxwalk ships"]),
    "n_q": ("n_q=5,", "n_q=4,", None,
            ["torso.py: walker torso: its model has 5 coordinates", "n_q = 4"]),
    # its model
    "build raises": ('p["m_t"] * p["r_t"] ** 2', 'p["m_t"] * p["r_nope"] ** 2', None,
                     ["torso.py: walker torso: building its model raised KeyError",
                      "'r_nope'", "torso.py line"]),
    "contact on an unknown body": ("bld.contact(leg,", "bld.contact(leg + 7,", None,
                                   ["walker torso", "contact: unknown body index 7"]),
    "actuator on an unknown body": ("    bld.lumped(HIP", "    bld.actuator(torso, 9)\n"
                                    "    bld.lumped(HIP", None,
                                    ["walker torso", "actuator: unknown body index 9"]),
    "a third foot": ("    bld.lumped(HIP", "    bld.contact(torso, pos=(0.0, 0.3), "
                     "foot=\"nose\")\n    bld.lumped(HIP", None,
                     ["its feet are left, right, nose", "two feet"]),
    "no phases": ('strategies=default_strategies(strategies["ground_clearance"])',
                  "strategies=()", None, ["its strategies lack PhaseBookkeeping"]),
    "a strategy on elements it lacks": (
        'strategies=default_strategies(strategies["ground_clearance"])',
        'strategies=default_strategies() + (jaxwalk.KneeLock(stops=(0, 1), '
        'locks=(0, 1)),)', None,
        ["walker torso: KneeLock.stops names knee stops 0; the walker has none"]),
    "a strategy with one index too many": (
        'strategies=default_strategies(strategies["ground_clearance"])',
        'strategies=default_strategies() + (jaxwalk.HipActuation(hips=(0, 0, 0), '
        'locks=(0, 0)),)', None,
        ["HipActuation.hips names 3 actuators, one per foot is needed (2)"]),
    "strategies out of order": (
        'strategies=default_strategies(strategies["ground_clearance"])',
        'strategies=tuple(reversed(default_strategies()))', None,
        ["strategy Periodicity reads the steps' speeds that PhaseBookkeeping sets",
         "PhaseBookkeeping is strategy 2 and Periodicity strategy 0"]),
    "cross checks raise": ('if p["rho"] >= p["l"]:', 'if p["nope"]:', None,
                           ["torso.py: walker torso: its cross_checks raised KeyError"]),
    # its state
    "state of the wrong length": ("return jnp.concatenate([q, qd])",
                                  "return jnp.concatenate([q, qd[:4]])", None,
                                  ["its initial_state gives shape (9,)", "10 values"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_walker_is_refused_in_one_line_before_any_work(capsys, tmp_path, case):
    old, new, edit, expected = CASES[case]
    if new is not None and "jaxwalk." in new:
        new = new.replace("jaxwalk.", "__import__('jaxwalk').")
    _refused(capsys, _copy(tmp_path, old, new, edit), *expected)


def test_a_walker_is_found_by_file_module_and_entry_point(tmp_path, monkeypatch):
    # the file, relative to the config's folder, and recorded by its absolute path
    cfg = jw.load_config(CONFIG)
    walker = cfg.walker
    assert isinstance(walker, jw.Walker) and walker.name == "torso"
    assert cfg.raw["walker"]["type"] == f"{EXAMPLE}:TORSO"
    assert len(cfg.raw["walker"]["sha256"]) == 64
    assert jw.load_walker("examples/torso.py:TORSO", ROOT) is walker  # executed once
    # the record finds it again from any folder, and is the same config
    monkeypatch.chdir(tmp_path)
    again = jw.make_config(walker, {"k_c": 9.392e5, "c_c": 1.6879e7})
    assert again.walker is walker and again.raw["walker"] == cfg.raw["walker"]
    # a module on the path, and an installed package's entry point
    (tmp_path / "mywalkers.py").write_text(EXAMPLE.read_text())
    info = tmp_path / "mywalkers-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mywalkers\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[jaxwalk.walkers]\nmytorso = mywalkers:TORSO\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    by_module = jw.load_walker("mywalkers:TORSO")
    by_entry_point = jw.load_walker("mytorso")
    assert by_module is by_entry_point and by_module is not walker
    assert by_module.params.keys() == walker.params.keys()
    cfg = jw.make_config("mytorso", {"k_c": 9.392e5, "c_c": 1.6879e7})
    assert cfg.raw["walker"]["type"] == "mytorso"
    with pytest.raises(jw.WalkerError, match="unknown walker; allowed: compass, flatfoot, "
                       "kneed, mytorso, or 'FILE.py:NAME'"):
        jw.load_walker("biped")
    with pytest.raises(jw.WalkerError, match="no module named 'nomodule'"):
        jw.load_walker("nomodule:W")
    sys.modules.pop("mywalkers", None)


def test_an_edited_walker_is_another_config(tmp_path):
    # results record the walker file's SHA-256: a folder made with one version of
    # the walker refuses another, and its record no longer loads once the file
    # changed (a resume or a picture would mix two walkers)
    cfg_path = _copy(tmp_path)
    cfg = jw.load_config(cfg_path)
    raw = json.loads(json.dumps(cfg.raw))
    assert jw.internal.config_from_dict(raw).walker is cfg.walker
    walker_file = tmp_path / "torso.py"
    walker_file.write_text(walker_file.read_text().replace("k_t\": Param(10.0",
                                                           "k_t\": Param(11.0"))
    edited = jw.load_config(cfg_path)
    assert edited.raw["walker"]["sha256"] != raw["walker"]["sha256"]
    assert edited.walker is not cfg.walker
    with pytest.raises(jw.ConfigError, match="walker.sha256 = .*is another version of "
                       "the walker now"):
        jw.internal.config_from_dict(raw)


def test_keys_lists_a_walker_of_ones_own(capsys):
    code = main(["keys", f"{EXAMPLE}:TORSO"])
    out, _ = capsys.readouterr()
    assert code == 0
    assert "params.k_t" in out and "N m/rad" in out and "grid.theta_h" in out
    assert main(["keys", "nofile.py:W"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_a_malformed_walker_raises_where_it_is_made():
    spec = dict(name="w", doc="", params={}, initial={}, build=print,
                initial_state=print, n_q=4)
    jw.Walker(**spec)
    bad = {
        "params": ({"l": 1.0}, "params.l is a float, not a jaxwalk.Param"),
        "initial": ({"k_c": jw.Param(1.0, "-", "x")}, "k_c: a key of two sections"),
        "n_q": (2, "n_q = 2: must be an integer >= 3"),
        "strategies": ({"knee": True}, "strategies key 'knee': unknown"),
        "build": (None, "build must be a function"),
    }
    for field, (value, message) in bad.items():
        with pytest.raises(ValueError, match=message):
            jw.Walker(**{**spec, field: value})
    with pytest.raises(ValueError, match="params.l: default 'a' is not a float"):
        jw.Walker(**{**spec, "params": {"l": jw.Param("a", "m", "length")}})
    with pytest.raises(ValueError, match=r"default -1.0 fails its own check \(> 0\)"):
        jw.Walker(**{**spec, "params": {"l": jw.Param(-1.0, "m", "length",
                                                      **jw.positive())}})


SHIPPED = ["_compass.py", "_flatfoot.py", "_kneed.py"]


@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_walkers_are_written_with_public_names(name):
    # every name a shipped walker takes from jaxwalk (outside the walkers
    # themselves) is public and the same object, so the three are worked examples
    import ast
    import importlib

    tree = ast.parse((ROOT / "jaxwalk" / "walkers" / name).read_text())
    used = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level and node.module not in (
                "_flatfoot", "_compass"):
            mod = importlib.import_module(
                ("jaxwalk." if node.level == 2 else "jaxwalk.walkers.") + node.module)
            for a in node.names:
                assert a.name in jw.__all__, f"{name}: {node.module}.{a.name} is not public"
                assert getattr(jw, a.name) is getattr(mod, a.name)
                used.append(a.name)
    assert {"ModelBuilder", "Walker", "Param", "contact_law", "ground"} <= set(used)
