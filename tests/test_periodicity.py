"""Periodicity per gait cycle (`periodicity.per = "cycle"`): the cycle's figures
from its two footfalls, the test on a constructed period-two sequence, and the
report of a cycle of the compass walker's period-one gait against two steps (the
stride map against the step map: tests/test_continuation.py)."""

import math

import numpy as np
import pytest

import jaxwalk as jw
from jaxwalk import ConfigError, load_config
from jaxwalk.internal import cycle_stats, periodicity_test

CYCLE = ["periodicity.per='cycle'"]


def _ring(stats, n_check):
    return np.asarray(stats[-n_check:])


def test_cycle_figures_and_test_on_a_period_two_sequence():
    # A constructed sequence of footfalls alternating a long fast step and a short
    # slow one (period two): per footfall the speeds never settle, per cycle every
    # cycle is the same. Reference: the cycle's figures by hand (lengths and
    # periods add; speed = hip displacement / time).
    a, b = np.array([0.8, 0.7, 1.1]), np.array([0.6, 0.8, 0.75])
    feet = np.array([a, b] * 6)
    got = np.asarray(cycle_stats(a, b))
    np.testing.assert_allclose(got, [1.4, 1.5, (1.1 * 0.7 + 0.75 * 0.8) / 1.5], rtol=1e-15)
    cycles = np.asarray(cycle_stats(feet[:-1], feet[1:]))  # the cycle ending at each
    assert not bool(periodicity_test(_ring(feet, 5), 5, 5e-5))
    assert bool(periodicity_test(_ring(cycles, 5), 5, 5e-5))
    # a period-four sequence is periodic neither way
    c = np.array([0.6, 0.8, 0.70])
    feet4 = np.array([a, b, a, c] * 4)
    cycles4 = np.asarray(cycle_stats(feet4[:-1], feet4[1:]))
    assert not bool(periodicity_test(_ring(cycles4, 5), 5, 5e-5))


def test_per_cycle_needs_a_record_one_longer():
    with pytest.raises(ConfigError, match="n_check \\+ 1"):
        load_config("configs/compass.toml", [*CYCLE, "events.max_steps=5"])
    with pytest.raises(ConfigError, match="periodicity.per"):
        load_config("configs/compass.toml", ["periodicity.per='stride'"])


def test_cycle_report_sums_two_steps(compass_cfg, compass_walk):
    # Reference: the passive walker's mCOT is sin(gamma) for any whole number of
    # steps (energy balance), and a cycle of a period-one gait holds two equal
    # steps: twice the work and length of the footfall report.
    cfg = load_config("configs/compass.toml", CYCLE)
    n = int(compass_walk.n_steps)
    y_s, lead = np.asarray(compass_walk.section_y[n]), int(compass_walk.section_lead[n])
    period = float(compass_walk.gait_period)
    rc = jw.step_report(cfg, y_s, lead, period_hint=2 * period)
    rf = jw.step_report(compass_cfg, y_s, lead, period_hint=period)
    assert rc["per"] == "cycle" and rf["per"] == "footfall"
    assert rc["mcot"] == pytest.approx(rc["mcot_expected"], rel=1e-4)
    # both from the same footfall of the walk, periodic to eps_c = 5e-5 m/s: the
    # second step repeats the first to that (measured 7e-6 between two walks)
    assert rc["step_length"] == pytest.approx(2 * rf["step_length"], rel=3e-5)
    assert rc["step_period"] == pytest.approx(2 * rf["step_period"], rel=3e-5)
    assert rc["balance"]["input"] == pytest.approx(2 * rf["balance"]["input"], rel=3e-5)
    # the energy balance over the cycle closes: measured 1.1e-6 of the input; the
    # smallest loss source (a foot's friction) is 1.4e-2 of it
    assert abs(rc["balance"]["relative_residual"]) < 1e-5
    assert math.isfinite(rc["double_support"])
    assert rc["double_support"] == pytest.approx(rf["double_support"], abs=1e-3)
