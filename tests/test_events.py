"""Events located in time: the root finding on a constructed dense output against
closed forms, two events of one step in time order, and the smooth step maps
that follow (Newton's quadratic convergence on the flat-foot gait)."""

import importlib
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import load_config, refine
from jaxwalk.internal import (
    config_step_options,
    event_floors,
    foot_event_values,
    locate,
    walk_to_gait,
)


class _Cubic:
    """A dense output y(t) = (t^3, t) on a step, as a solver's interpolation."""

    def evaluate(self, t):
        return jnp.stack([t ** 3, t])


def _obs(g):
    g = jnp.asarray(g, dtype=float)
    return types.SimpleNamespace(g=g, cond=g > 0)


def _events(a, b):
    # g_0 = y_0 - a (crosses at t = a^(1/3)), g_1 = y_0 - b (at b^(1/3))
    return lambda model, y: jnp.stack([y[0] - a, y[0] - b])


def test_a_crossing_is_located_to_round_off_against_its_closed_form():
    # t^3 = 0.3 inside [0.5, 0.8]: the linear estimate between the step's ends is
    # 2e-2 s off (the cubic bends); the located time must be the cube root
    t0, t1, c = 0.5, 0.8, 0.3
    ev = _events(c, 10.0)
    g0, g1 = ev(None, _Cubic().evaluate(t0)), ev(None, _Cubic().evaluate(t1))
    cut, ts, k = locate(ev, None, jnp.asarray(t0), jnp.asarray(t1), _Cubic(), _obs(g0),
                        _obs(g1), jnp.array([True, True]), 1e-10)
    assert bool(cut) and int(k) == 0
    assert abs(float(ts) - c ** (1 / 3)) < 1e-12  # measured: 0 (round-off)


def test_two_events_in_one_step_come_in_time_order():
    # y_0 = t^3 crosses 0.2 at 0.5848 and 0.4 at 0.7368, both inside [0.5, 0.8]
    t0, t1 = jnp.asarray(0.5), jnp.asarray(0.8)
    ev = _events(0.2, 0.4)
    g0, g1 = ev(None, _Cubic().evaluate(t0)), ev(None, _Cubic().evaluate(t1))
    cut, ts, k = locate(ev, None, t0, t1, _Cubic(), _obs(g0), _obs(g1),
                        jnp.array([True, True]), 1e-10)
    assert bool(cut) and int(k) == 0 and abs(float(ts) - 0.2 ** (1 / 3)) < 1e-12
    # the step redone to that time, the first event flipped: the second is next
    g_cut = ev(None, _Cubic().evaluate(ts))
    prev = types.SimpleNamespace(g=g_cut, cond=jnp.array([True, False]))
    cut, ts2, k2 = locate(ev, None, ts, t1, _Cubic(), prev, _obs(g1),
                          jnp.array([True, True]), 1e-10)
    assert bool(cut) and int(k2) == 1 and abs(float(ts2) - 0.4 ** (1 / 3)) < 1e-12
    # an inactive event is not located: the step is not cut for it
    cut, ts3, _ = locate(ev, None, t0, t1, _Cubic(), _obs(g0), _obs(g1),
                         jnp.array([False, False]), 1e-10)
    assert not bool(cut) and float(ts3) == 0.8


class _Touchdown:
    """A foot's force event through a touchdown: y(t) = (t), g = -c before the
    contact time t_c (no force: F^(2/3) - thr^(2/3) flat at -thr^(2/3)), then
    rising linearly, crossing 0 at t_c + c / s."""

    def evaluate(self, t):
        return jnp.stack([t])


def test_a_crossing_after_a_flat_stretch_is_located():
    # The touchdown late in the step: the linear estimate from the ends falls on
    # the flat part (g' = 0, at 6 % of the step), where Newton cannot step.
    # Found on the compass step map (the landing foot's foot-on 97 % into a
    # step): a secant pinned to the flat end crept 5 % a pass, stopped after 40
    # passes on the flat part, and the last Newton step's 0/0 threw the root
    # past the step's end: no cut, the switch at the step's end (2.3e-7 s
    # late), and the map jumped by 5.5e-6.
    t0, t1, tc, c, slope = 0.0, 1.0, 0.96, 1e-4, 4e-2
    root = tc + c / slope

    def ev(model, y):
        return jnp.stack([jnp.where(y[0] > tc, slope * (y[0] - tc), 0.0) - c])

    g0, g1 = ev(None, jnp.array([t0])), ev(None, jnp.array([t1]))
    cut, ts, k = locate(ev, None, jnp.asarray(t0), jnp.asarray(t1), _Touchdown(),
                        _obs(g0), _obs(g1), jnp.array([True]), 1e-10)
    assert bool(cut) and int(k) == 0
    assert abs(float(ts) - root) < 1e-12  # measured: 0 (g is linear past t_c)


def test_a_newton_step_on_the_bracket_end_ends_the_iteration():
    # g linear, its linear estimate exact: Newton's first step does not move
    # (round-off puts it on the bracket's end). It is the root, and taken: the
    # iteration stops at once (each g evaluation counted as it runs). Before,
    # that step counted as leaving the bracket and bisection threw the root away
    # after every halving, until the bracket itself was below the tolerance: 31
    # evaluations here (up to 35 iterations on a flat-foot walk's foot-offs,
    # where they are the location's cost in a cell map).
    calls = []

    def ev(model, y):
        jax.debug.callback(lambda: calls.append(1))
        return jnp.stack([y[0] - 0.3])

    g0, g1 = ev(None, jnp.array([0.0])), ev(None, jnp.array([1.0]))
    calls.clear()
    cut, ts, k = locate(ev, None, jnp.asarray(0.0), jnp.asarray(1.0), _Touchdown(),
                        _obs(g0), _obs(g1), jnp.array([True]), 1e-10)
    jax.effects_barrier()
    assert bool(cut) and float(ts) == 0.3
    assert len(calls) <= 3  # measured: 2 (one iteration, the derivatives' last step)


@pytest.mark.parametrize("p", [2 / 3, 4 / 3, 1.0])
@pytest.mark.parametrize("kind", ["foot-off", "foot-on"])
@pytest.mark.parametrize("tc", [0.05, 0.97])
def test_a_force_crossing_on_its_floor_takes_few_iterations(kind, p, tc):
    # A foot's force function phi - eps, phi = F^(2/3) >= 0, reaches its
    # threshold inside the contact law's smoothed onset or damping clip, where
    # phi goes as a power p of the time to the moment t_c the force vanishes
    # (p = 4/3 in the smoothed onset, 2/3 at the damping's clip, 1 past the
    # onset), and rests on its floor -eps beyond it (no force). Closed-form
    # root t_c -+ (eps / C)^(1/p), the force's end near either end of the step.
    # Newton alone (no floor given) took 4 to 24 evaluations over these cases,
    # overshooting onto the floor and bisecting back (10 to 17 iterations a
    # foot-off on the flat-foot walk, each one the cost of the whole block in a
    # cell map); the power-law step from the last two iterates, started from the
    # end off the floor, takes 3 to 5 (measured, the derivatives' last step
    # included).
    eps, calls = 1e-4, []

    def ev(model, y):
        jax.debug.callback(lambda: calls.append(1))
        s = tc - y[0] if kind == "foot-off" else y[0] - tc
        return jnp.stack([jnp.where(s > 0, jnp.abs(s), 0.0) ** p - eps])

    root = tc - eps ** (1 / p) if kind == "foot-off" else tc + eps ** (1 / p)
    g0, g1 = ev(None, jnp.array([0.0])), ev(None, jnp.array([1.0]))
    calls.clear()
    cut, ts, k = locate(ev, None, jnp.asarray(0.0), jnp.asarray(1.0), _Touchdown(),
                        _obs(g0), _obs(g1), jnp.array([True]), 1e-10,
                        jnp.array([eps]))
    jax.effects_barrier()
    assert bool(cut) and int(k) == 0
    assert abs(float(ts) - root) < 1e-12  # measured: 0
    assert len(calls) <= 5  # measured: 3 (p = 1) to 5


def test_the_floors_are_the_force_functions_own():
    # the floor given for a force function is the value it takes with no force,
    # bit for bit (the iteration tells the floor from the other side by it), at
    # thresholds where thr^(2/3) computed otherwise (a power) differs from the
    # cube root squared in its last bits (measured: 0.5, 0.3, 7 N; not at 1e-6 N
    # under the compiler options jaxwalk sets)
    nf = 2
    for thr in (1e-6, 0.5, 0.3, 7.0):
        g = foot_event_values(jnp.zeros(nf), jnp.full(nf, -0.1),
                              jnp.array([0.0, 0.3]), thr)
        fl = np.asarray(event_floors(nf, thr, g.shape[0] + 2))
        assert fl.shape == (3 * nf + 2,)
        assert np.all(np.asarray(g[:nf]) + fl[:nf] == 0.0), thr
        assert np.all(fl[nf:] == 0.0)


def test_a_crossing_at_the_step_start_is_not_cut():
    # g sits on its boundary at t0 (a condition just located there): no empty
    # step, the step's end applies the switch
    t0, t1 = jnp.asarray(0.3 ** (1 / 3)), jnp.asarray(0.8)
    ev = _events(0.3, 10.0)
    g0 = ev(None, _Cubic().evaluate(t0)) - jnp.array([1e-17, 0.0])
    cut, ts, _ = locate(ev, None, t0, t1, _Cubic(), _obs(g0),
                        _obs(ev(None, _Cubic().evaluate(t1))), jnp.array([True, True]),
                        1e-10)
    assert not bool(cut) and float(ts) == 0.8


def test_foot_force_event_is_the_two_thirds_power():
    # F^(2/3) - thr^(2/3): the sign of F - thr, and about linear in the depth of a
    # Hunt-Crossley force k d^1.5 (the ratio of two depths' values is theirs)
    k, thr = 1e6, 1e-6
    d = np.array([1e-6, 4e-6])
    g = np.asarray(foot_event_values(jnp.asarray(k * d ** 1.5), jnp.asarray(d),
                                     jnp.asarray([0.0, 1.0]), thr))
    assert np.all(g[:2] > 0)
    np.testing.assert_allclose((g[1] + thr ** (2 / 3)) / (g[0] + thr ** (2 / 3)), 4.0,
                               rtol=1e-12)
    assert np.all(g[2:4] < 0)  # both below the ground: not clear
    assert g[4] == -1.0 and g[5] == 1.0  # the right foot is ahead by 1 m
    g0 = np.asarray(foot_event_values(jnp.zeros(2), -jnp.ones(2), jnp.zeros(2), thr))
    np.testing.assert_allclose(g0[:2], -(thr ** (2 / 3)), rtol=1e-15)
    assert np.all(np.isfinite(g0))


def test_newton_converges_quadratically_on_the_flatfoot_step_map(monkeypatch):
    """Switches located in time make the step map smooth: from the gait's last
    footfall, Newton's second residual is about the square of the first (measured
    r1 / r0^2 = 0.12, r0 = 3.4e-4), where switches at step ends left it at 1e-4. A
    Jacobian off by a relative e converges only linearly, r1 ~ e r0: the bound
    r1 < r0^2 fails for e > 3e-4. (The compass gait's: tests/test_stepmap.py.)
    Newton's passes alone (no chord pass after the second: the chord method's
    program is the compass gait's to test, and one more program here would be
    compiled for this test alone)."""
    section = importlib.import_module("jaxwalk._studies._section")  # the chord rule's home
    monkeypatch.setattr(section, "CHORD_FROM", 0.0)
    cfg = load_config("configs/flatfoot.toml")
    gait = walk_to_gait(cfg, "test")
    opts = config_step_options(cfg, gait.step_period)
    r = refine(gait.model, opts, gait.left_footfall[None, 1:], iterations=2, tol=1e-13)
    res = r["residual"][0]
    assert r["passes"] == ["newton"] * 3
    assert 1e-6 < res[0] < 1e-3  # measured 3.40e-4
    assert res[1] < res[0] ** 2  # measured 1.40e-8
    # then on the map's noise: its values jump by up to 5e-10 between neighbouring
    # starts (1e-10 typical) at the [refine] tolerance 1e-10 and at 1e-11 alike
    # (measured along two axes, 41 starts each): measured 4.77e-11 after two
    # updates from this start
    assert res[2] < 1e-9
