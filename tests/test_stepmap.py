"""The step map: forward-mode derivatives against finite differences, Newton
refinement of the compass gait, Floquet multipliers, the refine command and its
verdict when Newton does not converge."""

import importlib
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwalk as jw
from jaxwalk import OUTCOME_NAMES, load_config, main, refine, section_map
from jaxwalk.internal import (
    cellmap_fixed_points,
    config_step_options,
    contact_state,
    foot_max,
    foot_sums,
    footfall_phase,
    mirror_permutation,
    write_npz,
)

PERIODIC, FELL = OUTCOME_NAMES.index("periodic"), OUTCOME_NAMES.index("fell")


@pytest.fixture(scope="module")
def compass_refined(compass_cfg, compass_walk):
    """The last two footfalls of the compass walk into its gait (a left one, and a
    right one seen through the mirror), refined at once (as `jaxwalk refine`: the
    step map at the `[refine]` defaults, Dopri5 at 1e-10)."""
    cfg, walk = compass_cfg, compass_walk
    model = cfg.model()
    n = int(walk.n_steps)
    sections = np.asarray(walk.section_y[n - 1: n + 1])
    leads = np.asarray(walk.section_lead[n - 1: n + 1])
    perm = mirror_permutation(model.structure)
    left = np.where(leads[:, None] == 1, sections[:, perm], sections)
    opts = config_step_options(cfg, float(walk.gait_period))
    # tol: the round-off floor the test below asks for (measured 7e-14 to 1.5e-13)
    r = refine(model, opts, left[:, 1:], iterations=5, tol=1e-12)
    return cfg, model, opts, left[:, 1:], r, sections, leads, float(walk.gait_period)


def test_mirror_swaps_left_and_right():
    cfg = load_config("configs/kneed.toml")
    perm = mirror_permutation(cfg.model().structure)
    # (x, y, thighs L R, shanks L R, feet L R) and the same for the rates
    assert list(perm[:8]) == [0, 1, 3, 2, 5, 4, 7, 6]
    assert list(perm[8:]) == [8 + i for i in perm[:8]]


def test_newton_converges_far_below_the_periodicity_test(compass_refined):
    _, _, _, u0, r, _, _, _ = compass_refined
    res = r["residual"][0]
    # Switches located in time and step sizes held fixed by the derivatives make
    # the map smooth and its Jacobian the flow's on the step grid: Newton
    # converges quadratically (measured 8.6e-5, 1.7e-9, 7.2e-14), down to the
    # map's floor (~1e-13 at 1e-10).
    assert res[0] < 1e-3  # the cell map's gait is already close
    for row in r["residual"]:
        # quadratic from the walk's footfalls (measured r1 / r0^2 = 0.047 and
        # 0.23): a Jacobian off by a relative e gives only e * r0
        assert row[1] < row[0] ** 2, row
        for a, b in zip(row[1:-1], row[2:]):
            # below 1e-7 the map's own noise at 1e-10 (jumps of 1e-10 to 1e-9
            # where the step sequence changes) sets the gain: measured 0.033
            if a > 1e-11:  # above the round-off floor
                assert b < 0.1 * a, row
        assert row[-1] < 1e-12
    # it stops there: fewer passes than the 5 updates allowed (+ 1) when the
    # round-off floor is reached sooner (~1e-3 gained per pass from 7e-4)
    assert max(len(row) for row in r["residual"]) < 6
    assert np.abs(r["u"][0] - u0[0]).max() < 1e-3  # the same gait, sharpened
    # both footfalls refine to one fixed point
    assert np.abs(r["u"][0] - r["u"][1]).max() < 1e-9


def test_chord_passes_reach_newtons_fixed_point(compass_refined, monkeypatch):
    # Once a Newton pass has evaluated the Jacobian where |P(u) - u| < CHORD_FROM
    # (here 1.7e-9 and 2.3e-8 after the walk's 7e-4 and 8.6e-5), the passes reuse
    # it and evaluate P alone: the fixture's third pass on.
    sm = importlib.import_module(section_map.__module__)  # the chord rule's home
    _, model, opts, u0, r, _, _, _ = compass_refined
    kinds = r["passes"]
    assert kinds[:2] == ["newton", "newton"] and kinds[2] == "chord", kinds
    for row in r["residual"]:  # each chord pass gains as a Newton pass would
        for k in range(2, len(row)):
            if kinds[k] == "chord" and row[k - 1] > 1e-11:  # above round-off
                assert row[k] < sm.CHORD_GAIN * row[k - 1], row
    # Reference: Newton's method alone from the same starts (the chord method
    # off). The same fixed point to the map's floor (measured 1.7e-13 and 1.1e-13
    # apart), and the multipliers of a Jacobian evaluated 2.3e-8 from the
    # fixed point (in |P(u) - u|) those of the Jacobian there to about that
    # (measured 7.2e-8 relative on the moduli above 1e-3)
    monkeypatch.setattr(sm, "CHORD_FROM", 0.0)
    alone = refine(model, opts, u0, iterations=5, tol=1e-12)
    assert "chord" not in alone["passes"] and alone["converged"].all()
    np.testing.assert_allclose(r["u"], alone["u"], rtol=0, atol=1e-11)
    for a, b in zip(r["multipliers"], alone["multipliers"]):
        ma, mb = np.sort(np.abs(a))[::-1], np.sort(np.abs(b))[::-1]
        big = mb > 1e-3
        np.testing.assert_allclose(ma[big], mb[big], rtol=1e-6)


def test_the_step_figures_are_those_of_a_step_from_the_fixed_point(compass_refined):
    # refine takes the step's speed, length and period from its last Newton pass
    # (the map's own rollout there), not from one more rollout: they agree with a
    # rollout of one step from each fixed point (the last update, below 1e-12,
    # moves them by about as much; measured 3.7e-14 and 4.9e-14 relative)
    _, model, opts, _, r, _, _, _ = compass_refined
    for u, fig in zip(r["u"], r["figures"]):
        one = jw.simulate(model, np.concatenate([[0.0], u]), opts)
        want = [float(one.step_speed[1]), float(one.step_length[1]),
                float(one.step_period[1])]
        np.testing.assert_allclose(fig, want, rtol=1e-11)


def test_floquet_multipliers_of_the_stable_compass_gait(compass_refined):
    _, _, _, _, r, _, _, _ = compass_refined
    mod = np.abs(r["multipliers"][0])
    # The cell map calls this gait stable: every multiplier inside the unit circle.
    assert r["stable"][0] and mod.max() < 1.0
    # The section removes the direction along the flow: a multiplier at 0 (the
    # stiff contact directions decay within the step: more near 0).
    assert mod.min() < 1e-8
    # complex pairs come with their conjugates
    m = r["multipliers"][0]
    assert np.allclose(np.sort_complex(m), np.sort_complex(np.conj(m)))


@pytest.fixture(scope="module")
def compass_map(compass_refined):
    """P(u) of the compass gait, compiled once for the tests below."""
    _, model, opts, _, _, _, _, _ = compass_refined
    return jax.jit(section_map(model, opts))


def test_section_lies_on_the_landing_foot_touchdown(compass_refined, compass_map):
    # The section is the landing foot's foot-on, located in time: the state P
    # returns has that foot's (left, after the mirror) normal force at the
    # threshold to 1e-3 (measured 1e-6 and 1e-4 on two versions: the redone
    # integration step's end against the dense output's root, ~1e-11 m of depth
    # against the 1e-8 m where the force is 1e-6 N, i.e. ~3e-12 s; a section at
    # a step end is off by up to the step, 1e-4 s, where the force reaches
    # ~1e3 times the threshold) and its depth within the contact law's smoothing
    # of 0 (measured -2.7e-8 m: the smoothed force reaches 1e-6 N just before the
    # geometric touchdown).
    _, model, opts, _, r, _, _, _ = compass_refined
    y = np.concatenate([[0.0], np.asarray(compass_map(jnp.asarray(r["u"][0])))])
    n = model.structure.n_q
    gates = jw.Gates.all_on(model.structure)
    info = contact_state(model, jnp.asarray(y[:n]), jnp.asarray(y[n:]), gates)
    force = float(foot_sums(model, info.normal)[0])  # foot 0: the left
    assert abs(force / opts.force_threshold - 1.0) < 1e-3
    assert abs(float(foot_max(model, info.depth)[0])) < 1e-7


def test_jacobian_matches_central_differences(compass_refined, compass_map):
    _, model, opts, _, r, _, _, _ = compass_refined
    u = jnp.asarray(r["u"][0])
    p = compass_map
    jac = r["jacobian"][0]
    n = u.shape[0]
    h = 1e-6  # m, rad, m/s, rad/s: well above round-off, below the nonlinearity
    fd = np.stack([(np.asarray(p(u + h * e)) - np.asarray(p(u - h * e))) / (2 * h)
                   for e in np.eye(n)], axis=1)
    # The map follows the adaptive step sequence, which finite differences see
    # change and autodiff holds fixed: columns agree to 1 % of their size (about
    # 0.3 % measured; the y column, the stiff contact's, differs most).
    for k in range(n):
        scale = np.linalg.norm(fd[:, k]) + 1e-6
        assert np.linalg.norm(jac[:, k] - fd[:, k]) < 1e-2 * scale, k


def test_cell_map_candidates_merge_into_one_gait(compass_refined):
    cfg, _, _, _, _, sections, leads, period = compass_refined
    # two periodic cells of a cell map whose last sections are the two footfalls
    arrays = {"outcome": np.array([PERIODIC, PERIODIC, FELL]),
              "section_state": np.concatenate([sections, sections[:1]]),
              "n_steps": np.array([6 + leads[0], 6 + leads[1], 1]),
              "gait_period": np.array([period, period - 1e-4, np.nan]),
              "gait_id": np.array([0, 0, -1])}
    r = cellmap_fixed_points(cfg, arrays, iterations=5)
    # one candidate per gait of the map, converged: one fixed point of two cells
    assert r["candidates"] == r["converged"] == 1 and r["failed"] == []
    assert len(r["gaits"]) == 1 and r["gaits"][0]["cells"] == 2
    g = r["gaits"][0]
    assert g["stable"] and g["step_period"] == pytest.approx(0.489, abs=1e-3)


def test_refine_and_report_read_a_cell_map_folder(compass_refined, tmp_path, capsys):
    # The folder of a cell map whose two periodic cells end on the walk's last two
    # footfalls (as the test above, through the command line: the results files'
    # reader, one candidate per gait, the JSON): refine reaches the gait's fixed
    # point, report the gait's step, both the walk's (period 0.489 s).
    cfg, _, _, _, _, sections, leads, period = compass_refined
    folder = tmp_path / "map"
    folder.mkdir()
    speed = float(compass_walk_speed(sections, period))
    arrays = {"outcome": np.array([PERIODIC, PERIODIC, FELL], np.int32),
              "reason": np.zeros(3, np.int32), "gait_id": np.array([0, 0, -1]),
              "n_steps": np.array([6 + leads[0], 6 + leads[1], 1]),
              "step_speed": np.zeros((3, 1)), "gait_speed": np.array([speed, speed, np.nan]),
              "gait_period": np.array([period, period, np.nan]),
              "section_state": np.concatenate([sections, sections[:1]]),
              "axis_theta_h": np.array([0.5, 0.6, 0.7])}
    write_npz(str(folder / "results.npz"), arrays, meta={
        "kind": "jaxwalk.cellmap", "walker": "compass", "axes": ["theta_h"],
        "config": cfg.raw})
    gait = {"speed": speed, "step_period": period, "cells": 2,
            "section_state": [float(v) for v in sections[0]],
            "section_phase": jw.PHASE_NAMES[footfall_phase(int(leads[0]))]}
    (folder / "summary.json").write_text(json.dumps({"gaits": [gait]}))
    assert main(["refine", str(folder), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["candidates"] == r["converged"] == 1 and r["failed"] == []
    (g,) = r["gaits"]
    assert g["cells"] == 2 and g["residual"] < 1e-10 and g["stable"]
    assert g["step_period"] == pytest.approx(0.489, abs=1e-3)
    assert main(["report", str(folder), "--json"]) == 0
    (rep,) = json.loads(capsys.readouterr().out)["gaits"]
    assert rep["step_period"] == pytest.approx(g["step_period"], rel=1e-4)
    assert rep["speed"] == pytest.approx(g["speed"], rel=1e-4)


def compass_walk_speed(sections, period):
    """The hip's speed over the step between two footfall states."""
    return (sections[1][0] - sections[0][0]) / period


def test_refine_command(capsys):
    # one compiled Newton pass serves any number of iterations (the fixture's)
    assert main(["refine", "configs/compass.toml", "--json", "--iterations", "5"]) == 0
    out, err = capsys.readouterr()
    r = json.loads(out)
    assert r["stable"] and r["residual"][-1] < 1e-11 and r["footfalls_agree"]
    assert r["periodicity_std"] < 5e-5  # the rollout's test, for comparison
    assert len(r["multipliers"]) == len(r["section_state"]) - 1 == 7
    assert r["step_period"] == pytest.approx(0.489, abs=1e-3)
    assert "Newton" in err
    # every pass is logged, and the passes end with the first footfall's
    # convergence (the reported one: its residuals are its own); the other
    # footfall, started 7e-4 away, would take one pass more (measured: 4 passes
    # against 3), its last iterate compared with the fixed point
    # against 3), its last iterate compared with the fixed point; the third is a
    # chord pass (the Jacobian of the second reused)
    assert r["passes"] == ["newton", "newton", "chord"] and len(r["residual"]) == 3
    assert err.count("Newton pass") == 2 and err.count("chord pass") == 1
    # the passes made ready during the walk are the ones that ran (a prefetch
    # whose key the passes did not have would still wait here, its work wasted)
    stepmap = importlib.import_module("jaxwalk._studies._stepmap")
    for p in (stepmap._newton_pass, stepmap._chord_pass):
        assert p._ready == {} and p.programs


@pytest.mark.parametrize("argv, key", [
    (["--iterations", "0"], "--iterations"),
    (["--set", "initial.omega_left_leg=3.0"], "reaches no periodic gait"),
])
def test_refine_bad_input(capsys, argv, key):
    code = main(["refine", "configs/compass.toml", *argv])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and key in errors[0], err


def test_refine_refuses_a_folder_that_is_no_cell_map(capsys, tmp_path):
    code = main(["refine", str(tmp_path)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and "not a cell map result" in errors[0], err


def test_refine_says_when_newton_does_not_converge(capsys):
    # (here, beside the fixture, whose compiled Newton pass it reuses) one update
    # cannot reach 1e-10 from the gait (1.7e-9 after it): no fixed point, a line
    # saying what to try, the JSON flag and exit status 1
    status = main(["refine", "configs/compass.toml", "--iterations", "1", "--json"])
    out, err = capsys.readouterr()
    assert status == 1
    r = json.loads(out)
    assert r["converged"] is False and r["stable"] is None
    assert r["residual"][-1] > r["tol"] == 1e-10 and r["newton"] == "max_steps"
    line = [x for x in err.splitlines() if "did not converge" in x]
    assert len(line) == 1 and "refine.rtol" in line[0] and "--iterations" in line[0]
    assert "after 1 update(s) (out of updates)" in line[0]
    status = main(["refine", "configs/compass.toml", "--iterations", "1",
                   "--set", "refine.tol=1e-7"])
    out, _ = capsys.readouterr()
    assert status == 0 and "fixed point of the step map" in out
    assert "stability: stable" in out
