"""Continuation in a parameter: the branch reproduces the gaits that rollouts find
at intermediate values, the study's scheme walks its scaled steps and declares a
failure, the command writes its table, and bad input is refused."""

import csv
import dataclasses
import importlib
import json

import numpy as np
import pytest
from helpers import COMPASS_COARSE, check_image

import jaxwalk as jw
from jaxwalk import load_config, main
from jaxwalk.internal import print_branch

TARGET = 2.35  # deg: the compass config's slope is 2.05
# The tests below run on the coarser step cap (COMPASS_COARSE, tests/helpers.py):
# the same gait, a third of the steps in every step map evaluation.


@pytest.fixture(scope="module")
def branch():
    cfg = load_config("configs/compass.toml", [COMPASS_COARSE])
    # the largest step the predictor allows (0.3 in (u, w)): the fewest points
    return cfg, jw.arclength_continuation(cfg, "slope_deg", TARGET, ds=0.3)


def test_branch_reaches_the_target_with_converged_stable_points(branch):
    _, r = branch
    assert r["reached"] and r["param"] == "ground.slope_deg"
    lam = [p["param"] for p in r["points"]]
    assert lam[0] == pytest.approx(2.05) and lam[-1] == pytest.approx(TARGET, abs=1e-12)
    assert np.all(np.diff(lam) > 0)  # no fold on this stretch
    assert len(lam) >= 4  # steps of at most 0.3 in (u, w), w in [0, 1]
    for p in r["points"]:
        assert p["residual"] < 1e-9 and p["stable"] and p["max_modulus"] < 1
    assert r["events"] == []
    # the corrector's pass made ready during the walk is the one that ran (a
    # prefetch whose key the passes did not have would still wait here)
    section = importlib.import_module("jaxwalk._studies._section")
    # (both passes: Newton's, and the chord method's near each solution)
    for program in (section._parametric_pass, section._parametric_chord):
        assert program._ready == {} and program.programs


def test_branch_reproduces_the_rollout_gait_at_an_intermediate_slope(branch):
    cfg, r = branch
    mid = r["points"][len(r["points"]) // 2]
    assert 2.05 < mid["param"] < TARGET
    # The gait a rollout from the config's own initial state walks into at that
    # slope (what a cell map finds), periodic by the study's test (std of the
    # speed < 5e-5 m/s over 5 steps): the branch's fixed point is its limit, so
    # they agree to a few times that test's tolerance.
    sim = load_config("configs/compass.toml",
                      [COMPASS_COARSE, f"ground.slope_deg={mid['param']!r}"])
    walk = jw.simulate(sim.model(), sim.initial_state(), sim.options)
    assert jw.OUTCOME_NAMES[int(walk.outcome)] == "periodic"
    assert float(walk.gait_speed) == pytest.approx(mid["speed"], abs=2e-4)
    assert float(walk.gait_period) == pytest.approx(mid["step_period"], abs=2e-4)


def test_a_branch_starts_from_a_given_state(branch):
    # From a point of the branch (its footfall state in the config, as a user
    # gives an unstable gait's, which no walk reaches), `from_state` continues
    # without walking: its first point is that fixed point. Here the walk cannot
    # reach the gait either: t_max (0.8 s) ends it before the periodicity test
    # can pass (5 steps of 0.49 s), while the state needs one step.
    cfg, r = branch
    mid = r["points"][len(r["points"]) // 2]
    y = mid["section_state"]
    n = len(y) // 2
    at = load_config("configs/compass.toml", [
        COMPASS_COARSE, f"ground.slope_deg={mid['param']!r}", f"initial.q={y[:n]}",
        f"initial.qd={y[n:]}", "integrate.t_max=0.8"])
    with pytest.raises(jw.ConfigError, match="reaches no periodic gait"):
        jw.arclength_continuation(at, "slope_deg", TARGET, ds=0.3, max_points=2)
    again = jw.arclength_continuation(at, "slope_deg", TARGET, ds=0.3, max_points=2,
                                      from_state=True)
    first = again["points"][0]
    assert first["param"] == pytest.approx(mid["param"], abs=1e-12)
    np.testing.assert_allclose(first["section_state"], y, atol=1e-8)  # Newton's tol
    assert first["step_period"] == pytest.approx(mid["step_period"], abs=1e-9)
    with pytest.raises(jw.ConfigError, match="needs the full state initial.q"):
        jw.arclength_continuation(cfg, "slope_deg", TARGET, from_state=True)


def test_study_scheme_declares_a_failure(branch):
    cfg, _ = branch
    # A passive walker cannot walk on level ground: the walk to 0 deg stops at
    # the first point whose rollout is not periodic, and the target has no gait.
    # d = 0.5 * 2.05 = 1.025: two points, 1.025 deg (periodic) and 0 deg.
    s = jw.study_continuation(cfg, "slope_deg", 0.0, sensitivity_value=0.5)
    assert len(s["points"]) == 2 and s["points"][0]["outcome"] == "periodic"
    assert not s["reached"] and s["failed_at"] is not None
    outcomes = [p["outcome"] for p in s["points"]]
    assert outcomes[-1] != "periodic" and set(outcomes[:-1]) <= {"periodic"}
    assert s["failed_at"] == s["points"][-1]["param"]


def test_continue_command_runs_the_study_scheme(branch, tmp_path, capsys):
    _, r = branch
    code = main(["continue", "configs/compass.toml", "--set", COMPASS_COARSE, "--param",
                 "slope_deg", "--to", str(TARGET), "--method", "study", "--sensitivity",
                 "4", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "reached the target" in out and "ground.slope_deg" in out
    s = json.loads((tmp_path / "continue_study_slope_deg.json").read_text())
    # d = 4 * 0.3 = 1.2 > 1: ceil(d) + 1 = 3 points from the start, the start
    # itself known: 2 rollouts, evenly spaced, the last at the target.
    assert s["distance"] == pytest.approx(1.2)
    assert [p["param"] for p in s["points"]] == pytest.approx(
        list(np.linspace(2.05, TARGET, 3)[1:]))
    assert s["reached"] and s["failed_at"] is None
    # its gait at the target is the branch's end (periodicity argument above)
    assert s["points"][-1]["speed"] == pytest.approx(r["points"][-1]["speed"], abs=2e-4)
    with open(tmp_path / "continue_study_slope_deg.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "ground.slope_deg" and len(rows) == 3
    assert float(rows[-1][0]) == pytest.approx(TARGET)
    check_image(tmp_path / "continue_study_slope_deg.png")
    assert not list(tmp_path.glob(".*"))  # no temporary files left


def test_branch_files_and_table(branch, tmp_path, capsys):
    _, r = branch
    paths = r.save(str(tmp_path / "b"))
    assert [p.rsplit(".", 1)[1] for p in paths] == ["csv", "json"]  # the picture is the CLI's
    # the result is a record: its fields are its keys, and its JSON file reads back
    # as the same mapping (so plots and tables take either)
    assert isinstance(r, jw.ArclengthBranch) and r.points is r["points"]
    with open(paths[1]) as f:
        doc = json.load(f)
    assert list(doc) == list(r) and doc == r
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.reached = False
    with pytest.raises(KeyError):
        r["no such field"]
    with open(paths[0]) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(r["points"])
    assert float(rows[-1]["max_modulus"]) == pytest.approx(r["points"][-1]["max_modulus"])
    print_branch(r)
    out = capsys.readouterr().out
    assert "branch: reached the target" in out
    assert len(out.splitlines()) == 3 + len(r["points"])


def test_the_stride_map_branch_is_the_step_map_branch_twice(branch):
    # periodicity.per = "cycle": the branch of the stride map P2 = S o S (two
    # footfalls, no mirror). The compass gait is period one, so at the start the
    # stride's length and period are twice the step's, the speed the same, and
    # the stride map's multipliers the squares of the step map's (dP2/du =
    # (M dS/du)^2 at a mirror-symmetric fixed point: the oracle is the step-map
    # branch of the fixture, computed on the other map).
    cfg, r = branch
    cyc = load_config("configs/compass.toml", [COMPASS_COARSE, "periodicity.per=cycle"])
    r2 = jw.arclength_continuation(cyc, "slope_deg", TARGET, ds=0.3, max_points=2)
    assert r2["per"] == "cycle" and r["per"] == "footfall"
    a, b = r["points"][0], r2["points"][0]
    assert b["param"] == a["param"] == pytest.approx(2.05)
    # measured: 3e-10 apart (the two fixed points, each to |F| < 1e-9)
    assert b["step_length"] == pytest.approx(2 * a["step_length"], rel=1e-7)
    assert b["step_period"] == pytest.approx(2 * a["step_period"], rel=1e-7)
    assert b["speed"] == pytest.approx(a["speed"], rel=1e-7)
    ma = np.sort(np.abs([complex(*z) for z in a["multipliers"]]))[::-1]
    mb = np.sort(np.abs([complex(*z) for z in b["multipliers"]]))[::-1]
    big = ma > 1e-3  # the small moduli are round-off of the section's direction
    # measured: 3.0e-5 (the complex pair, 0.18340 against 0.18339); the moduli
    # are good to about that at the maps' 1e-10 tolerance (they move by 1.7e-4
    # between 1e-8 and 1e-10). The step's figures in place of the stride's fail
    # the factor 2 above; a map of one footfall, the squares here.
    np.testing.assert_allclose(mb[big], ma[big] ** 2, rtol=1e-4)
    # and it moves on along the parameter
    assert len(r2["points"]) == 2 and r2["points"][1]["param"] > 2.05
    assert r2["points"][1]["residual"] < 1e-9 and r2["points"][1]["stable"]


@pytest.mark.parametrize("argv, key", [
    (["--param", "spring", "--to", "1"], "no such parameter"),
    (["--param", "case", "--to", "2"], "not a continuous parameter"),
    (["--param", "slope_deg", "--to", "60"], "ground.slope_deg = 60.0"),
    (["--param", "params.rho", "--to", "0.5"], "must be < params.l"),
    (["--param", "params.b", "--to", "0.2", "--set", "params.case=2"], "derived"),
    (["--param", "slope_deg", "--to", "2.05"], "nothing to continue"),
    (["--param", "slope_deg", "--to", "3", "--step", "5"], "--step"),
    (["--param", "slope_deg", "--to", "3", "--step", "-1"], "--step"),
    (["--param", "slope_deg", "--to", "3", "--max-points", "0"], "--max-points"),
    (["--param", "slope_deg", "--to", "3", "--set", "initial.omega_left_leg=3.0"],
     "reaches no periodic gait"),
])
def test_continue_bad_input(tmp_path, capsys, argv, key):
    code = main(["continue", "configs/compass.toml", *argv, "--out", str(tmp_path / "o")])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and key in errors[0], err
    o = tmp_path / "o"
    if key == "reaches no periodic gait":  # found by work: the folder made, empty
        assert not list(o.iterdir())
    else:  # refused before any work: no folder made
        assert not o.exists()
