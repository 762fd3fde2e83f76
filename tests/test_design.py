"""Gait design: Nelder-Mead over the study's walks and the gradient method through
the differentiable fixed point reach the same optimum; bad [optimize] sections
are refused."""

import importlib
import json

import pytest

import jaxwalk as jw
from jaxwalk import design_problem, load_config, main

SLOPE = 2.6  # deg: the compass config's [optimize] targets are its gait there


def _optimize(tmp_path, capsys, *sets):
    """`jaxwalk optimize` on the compass config (`--set` each of `sets`): the
    Nelder-Mead and gradient results, each found, each path of new bests only."""
    code = main(["optimize", "configs/compass.toml", *sum([["--set", s] for s in sets], []),
                 "--json", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 0, err
    r = json.loads(out)
    for res in r.values():
        assert res["found"]
        objectives = [p["objective"] for p in res["path"]]
        assert all(b < a for a, b in zip(objectives, objectives[1:]))  # new bests only
    return r["nelder-mead"], r["gradient"]


@pytest.mark.slow
def test_both_methods_find_the_slope_of_the_target_gait(tmp_path, capsys):
    nm, gr = _optimize(tmp_path, capsys)
    # The targets are the gait at 2.6 deg rounded to 1e-4 m and 1e-4 s: the
    # optimum lies within 2e-3 deg of 2.6 (the metrics change by ~4e-3 m and
    # 1e-3 s per degree) for both methods.
    for res in (nm, gr):
        assert res["optimum"]["x"]["ground.slope_deg"] == pytest.approx(SLOPE, abs=2e-3)
        assert res["optimum"]["objective"] < 1e-8
    assert gr["stable"] and gr["rollouts"] == 0  # Newton from point to point
    # the gradient method needs far fewer step-map evaluations than Nelder-Mead
    # needs rollouts (measured 16 against 30)
    assert gr["evaluations"] < nm["rollouts"]
    assert (tmp_path / "optimize_gradient.csv").read_text().count("\n") == len(gr["path"]) + 1
    assert json.loads((tmp_path / "optimize_nelder_mead.json").read_text()) == nm


def test_both_methods_step_towards_the_target_gait(tmp_path, capsys):
    # The slow test's run cut short (4 evaluations of Nelder-Mead, each a walk
    # into the gait; 2 gradient iterations, the program of each Newton pass the
    # continuation's in the slope): the gradient method already lands on the
    # target gait's slope (2.6 deg, within 2e-3 as the full run: measured
    # 2.59968 deg, objective 9e-10 after 2 iterations), and Nelder-Mead improves
    # on its start by more than tenfold (measured 5.67e-4 to 5.08e-5 in 4
    # evaluations, 8.6e-6 in 6), each path of new bests only.
    nm, gr = _optimize(tmp_path, capsys, "optimize.max_evals=4", "optimize.iterations=2")
    assert gr["optimum"]["x"]["ground.slope_deg"] == pytest.approx(SLOPE, abs=2e-3)
    assert gr["optimum"]["objective"] < 1e-8 and gr["stable"] and gr["rollouts"] == 0
    assert nm["optimum"]["objective"] < nm["path"][0]["objective"] / 10
    assert nm["evaluations"] <= 4
    # the fixed point's pass made ready during the walk is the one that ran (a
    # prefetch whose key the passes did not have would still wait here)
    section = importlib.import_module("jaxwalk._studies._section")
    # (both passes: Newton's, and the chord method's near each solution)
    for program in (section._parametric_pass, section._parametric_chord):
        assert program._ready == {} and program.programs


def test_the_flat_foot_config_states_the_studys_objective():
    prob = design_problem(load_config("configs/flatfoot.toml"))
    assert prob.names == ("ground.slope_deg", "params.k_a", "params.k_h")
    assert (prob.step_length, prob.step_period, prob.slope_weight, prob.penalty) == (
        1.25, 1.0, 1e-4, 100.0)
    assert prob.stride  # the study's 1.25 m in 1 s is two steps
    assert list(prob.x0) == [1.567, 364.73, 109.15]
    # f = (l - 1.25)^2 + (T - 1)^2 + 1e-4 gamma_deg, l and T a stride's: steps of
    # 0.65 m in 0.45 s make a 1.3 m stride in 0.9 s
    assert prob.objective(prob.x0, 0.65, 0.45) == pytest.approx(
        0.05**2 + 0.1**2 + 1e-4 * 1.567)
    # per cycle (the stride map) the gait's figures are a stride's already: the
    # same objective from a 1.3 m stride in 0.9 s; a step's target has no meaning
    cyc = design_problem(load_config("configs/flatfoot.toml", ["periodicity.per=cycle"]))
    assert cyc.objective(cyc.x0, 1.3, 0.9) == pytest.approx(prob.objective(prob.x0, 0.65, 0.45))
    with pytest.raises(jw.ConfigError, match="optimize.stride = true"):
        design_problem(load_config("configs/flatfoot.toml", ["periodicity.per=cycle",
                                                             "optimize.stride=false"]))


@pytest.mark.parametrize("variables, key", [
    ("{ spring = { lo = 1.0, hi = 2.0 } }", "no such parameter"),
    ("{ slope_deg = { lo = 3.0, hi = 1.0 } }", "lo = 3.0 must be < hi = 1.0"),
    ("{ slope_deg = { lo = 2.5, hi = 3.0 } }", "outside [2.5, 3.0]"),
    ("{ slope_deg = { lo = 1.0, hi = 60.0 } }", "ground.slope_deg = 60.0"),
    ("{ slope_deg = { lo = 1.0 } }", "must be { lo = ..., hi = ... }"),
    ("{ case = { lo = 0, hi = 2 } }", "not a continuous parameter"),
    ("{}", "no design variables"),
])
def test_optimize_bad_input(tmp_path, capsys, variables, key):
    code = main(["optimize", "configs/compass.toml", "--set",
                 f"optimize.variables={variables}", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and key in errors[0], err
    assert not list(tmp_path.iterdir())  # nothing written
