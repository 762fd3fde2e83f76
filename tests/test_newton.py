"""The one Newton (`jaxwalk.internal.newton_pass` and its drivers) against
iterations written out here in plain floats, on functions whose roots and
iterates are known: its update, each branch of its stop rule, its bounds, rows
that stop while others go on, and the host's pass-by-pass driving."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk.internal import (
    NewtonCode,
    newton,
    newton_jacobian,
    newton_pass,
    newton_start,
)


def _plain_newton(f, df, y, steps):
    """Newton's iterates on a scalar function, in Python floats (the oracle)."""
    out = [y]
    for _ in range(steps):
        y = y - f(y) / df(y)
        out.append(y)
    return out


def test_the_iterates_and_the_residuals_are_newtons():
    # y^2 - 2 from 3: each pass's residual is |f| at the plain iteration's iterate,
    # and the root is sqrt(2) to round-off once |f| < 1e-12 and the update is
    # below 1e-12 (1 + |y|): the update that met the rule is applied
    lin = newton_jacobian(lambda y: y**2 - 2.0)
    ref = _plain_newton(lambda y: y * y - 2.0, lambda y: 2.0 * y, 3.0, 8)
    state = newton_start(jnp.array([[3.0]]))
    seen = []
    while bool(state.running[0]):
        state = newton_pass(lin, state, tol=1e-12, step_tol=1e-12, max_steps=20)
        seen.append(float(state.residual[0]))
    assert int(state.code[0]) == NewtonCode.CONVERGED
    n = len(seen)
    np.testing.assert_allclose(seen, [abs(y * y - 2.0) for y in ref[:n]], rtol=1e-12,
                               atol=1e-16)
    # quadratic: 7, 1.4, 0.14, 2.2e-3, 6e-7, 4.5e-14: converged at the sixth
    # evaluation, its update (the sixth) applied
    assert n == 6 and int(state.steps[0]) == n
    assert abs(float(state.y[0, 0]) - math.sqrt(2.0)) <= 2.3e-16
    assert float(state.best[0]) == min(seen)


def test_each_branch_of_the_stop_rule():
    # four rows of one function f(y; c) = y^2 - c with c per row in y's second
    # entry held fixed (its residual 0): row 0 converges (c = 4), row 1 has no
    # real root (c = -1: iterates stay finite, it runs out of updates), row 2
    # starts at a NaN, row 3 is noisy below 1e-6 (a sawtooth of 2e-8 on the root
    # 1, in the values only, as a map integrated to a tolerance): its residual
    # stops halving there and it stalls
    def f(y):
        x, c = y[0], y[1]
        noise = jax.lax.stop_gradient(jnp.where(c == 1.0, 2e-8 * jnp.sin(1e9 * x), 0.0))
        return jnp.stack([x * x - c + noise, c - jax.lax.stop_gradient(c)])

    y0 = jnp.array([[3.0, 4.0], [0.5, -1.0], [jnp.nan, 4.0], [1.5, 1.0]])
    root = newton(newton_jacobian(f), y0, tol=1e-14, max_steps=12, stall=1e-6)
    codes = [NewtonCode(int(c)) for c in root.code]
    assert codes == [NewtonCode.CONVERGED, NewtonCode.MAX_STEPS, NewtonCode.NOT_FINITE,
                     NewtonCode.STALLED], codes
    assert float(root.y[0, 0]) == 2.0 and int(root.steps[1]) == 12
    assert np.all(np.isfinite(np.asarray(root.y[1])))
    assert 1e-12 < float(root.residual[3]) < 1e-6  # on the sawtooth, not its root
    # the plain iteration's 12 iterates for the row with no root
    ref = _plain_newton(lambda y: y * y + 1.0, lambda y: 2.0 * y, 0.5, 12)
    np.testing.assert_allclose(float(root.y[1, 0]), ref[-1], rtol=1e-9)


def test_a_stopped_row_keeps_its_values_and_the_bounds_hold():
    # y^3 = 8: row 0 (from 2.5) converges in a few passes; row 1 (from 1, whose
    # first update overshoots to 3) is held at or below its bound 1.5 and goes on:
    # row 0's iterate is kept exact from its stop on, row 1's never passes 1.5
    lin = newton_jacobian(lambda y: y**3 - 8.0)
    state = newton_start(jnp.array([[2.5], [1.0]]))
    ys, steps, codes = [], [], []
    for _ in range(8):
        state = newton_pass(lin, state, tol=1e-12, max_steps=7,
                            upper=jnp.array([[3.0], [1.5]]))
        ys.append(np.asarray(state.y).copy())
        steps.append(np.asarray(state.steps).copy())
        codes.append(int(state.code[0]))
    assert int(state.code[0]) == NewtonCode.CONVERGED
    stop = codes.index(NewtonCode.CONVERGED)
    assert stop < 6
    assert all(np.array_equal(y[0], ys[stop][0]) for y in ys[stop:])
    # its count of updates stops with it while row 1 goes on
    assert steps[-1][0] == steps[stop][0] < steps[-1][1]
    assert max(float(y[1, 0]) for y in ys) <= 1.5
    assert float(state.y[0, 0]) == 2.0


def test_the_loop_in_the_trace_is_batchable_and_differentiable():
    # vmapped over starts and parameters, and the root's derivative in the
    # parameter by forward mode through the loop: y(c) = sqrt(c), dy/dc = 1 / (2 y)
    def root(c, y0):
        lin = newton_jacobian(lambda y: y**2 - c)
        return newton(lin, y0.reshape(1, 1), tol=1e-13, step_tol=1e-13, max_steps=40).y[0, 0]

    cs = jnp.array([2.0, 3.0, 10.0])
    ys = jax.vmap(root)(cs, jnp.array([1.0, 5.0, 0.3]))
    np.testing.assert_allclose(np.asarray(ys), np.sqrt(np.asarray(cs)), rtol=2e-16)
    dy = jax.vmap(jax.jacfwd(root), in_axes=(0, 0))(cs, jnp.array([1.0, 5.0, 0.3]))
    np.testing.assert_allclose(np.asarray(dy), 0.5 / np.sqrt(np.asarray(cs)), rtol=1e-12)


def _noisy_map(noise: float, c: float = 2.0):
    """A `ParametricMap` on made-up equations: F(u; s) = (u0^2 - c - s, u1 - u0)
    + noise sin(1e9 u0) in the values only (a map integrated to a tolerance is
    noisy at about that level), g = (u0, u1, s); its root at s = 0 is u =
    (sqrt c, sqrt c), none for c < 0."""
    from jaxwalk.internal import ParametricMap, bordered_pass

    def fg(z):
        u0, u1, s = z
        wobble = jax.lax.stop_gradient(noise * jnp.sin(1e9 * u0))
        return jnp.stack([u0**2 - c - s + wobble, u1 - u0, u0, u1, s])

    return ParametricMap(n=2, m=1, _pass=bordered_pass(fg, 2),
                         _chord=bordered_pass(fg, 2, chord=True), _args=())


def test_a_chord_pass_on_its_programs_noise_hands_back_to_newton():
    # Two programs of one map (as P alone and P with its derivatives are): the
    # chord pass's values wobble by 1e-9 where the Newton pass's do not. Chord
    # passes from Newton's Jacobian reach that wobble and stop cutting the
    # residual; that is not the map's noise (Newton's program has none), so the
    # solve goes back to Newton's passes for good and converges to 1e-12
    # (measured 2.7e-16), where a chord pass that ended the solve as stalled
    # (its residual no longer halving below NOISE_MAX) gave no point, and
    # chord passes taken up again after each Newton pass put the wobble back
    # every other pass (2.4e-10 to the end). The passes: Newton's down to below
    # CHORD_FROM, the chord method's, then Newton's.
    from jaxwalk.internal import ParametricMap, bordered_pass, newton_correct

    def fg(noise):
        def f(z):
            u0, u1, s = z
            wobble = jax.lax.stop_gradient(noise * jnp.sin(1e9 * u0))
            return jnp.stack([u0**2 - 2.0 - s + wobble, u1 - u0, u0, u1, s])
        return f

    pmap = ParametricMap(n=2, m=1, _pass=bordered_pass(fg(0.0), 2),
                         _chord=bordered_pass(fg(1e-9), 2, chord=True), _args=())
    seen = {}
    sol = newton_correct(pmap, np.array([1.0, 1.2, 0.0]), None, 1e-12, 12, seen)
    assert sol is not None and sol.residual < 1e-12
    np.testing.assert_allclose(sol.z[:2], np.sqrt(2.0), rtol=1e-15)
    # where Newton's program wobbles too (by 1e-8: the iterates no longer
    # contract on it) the solve stalls on that noise, judged between two Newton
    # passes: no point
    noisy = ParametricMap(n=2, m=1, _pass=bordered_pass(fg(1e-8), 2),
                          _chord=bordered_pass(fg(1e-8), 2, chord=True), _args=())
    assert newton_correct(noisy, np.array([1.0, 1.2, 0.0]), None, 1e-12, 12, {}) is None


def test_the_first_fixed_point_retries_at_the_maps_noise_floor():
    # continuation's first fixed point (the bordered corrector at w = 0): on a
    # map noisy at 1e-8 a tolerance of 1e-10 is out of reach; the residual stalls
    # there (below NOISE_MAX), and the study retries once at 3 x the smallest
    # residual it saw, says so, and returns that point. Where the residual never
    # comes below NOISE_MAX (here: no root) there is no fixed point: an error.
    from jaxwalk import ConfigError, load_config
    from jaxwalk.internal import NOISE_MAX, first_fixed_point, newton_correct

    cfg = load_config("configs/compass.toml")
    z0, e_w = np.array([1.0, 1.2, 0.0]), np.eye(3)[-1]
    pmap, seen, said = _noisy_map(1e-8), {"tol": 1e-10}, []
    sol = first_fixed_point(cfg, lambda: newton_correct(pmap, z0, e_w, seen["tol"], 8, seen),
                            seen, said.append)
    assert seen["tol"] == 3.0 * seen["best"] and 1e-10 < seen["tol"] < 1e-7
    assert sol.residual < seen["tol"] and sol.tol == seen["tol"]
    np.testing.assert_allclose(sol.z[:2], np.sqrt(2.0), atol=1e-8)
    assert sol.z[2] == 0.0
    assert len(said) == 1 and "smooth to about" in said[0]
    assert seen["evaluations"] <= 2 * 9  # two solves of at most 8 updates each

    seen = {"tol": 1e-10}
    with pytest.raises(ConfigError, match="did not converge"):
        first_fixed_point(cfg, lambda: newton_correct(_noisy_map(1e-8, -1.0), z0, e_w,
                                                      seen["tol"], 8, seen), seen)
    assert seen["best"] > NOISE_MAX


def test_a_stall_adopts_the_floor_in_the_solve_that_meets_it():
    # the design's solve (s fixed, `on_stall` given): the stalled iterate is
    # converged at the floor's tolerance in the same solve, without a second one
    from jaxwalk.internal import newton_correct

    pmap, seen, floors = _noisy_map(1e-8), {}, []

    def on_stall(tol):
        floors.append(tol)
        return 3.0 * seen["best"]

    sol = newton_correct(pmap, np.array([1.0, 1.2, 0.0]), None, 1e-10, 8, seen,
                         on_stall=on_stall)
    assert sol is not None and floors == [1e-10] and sol.tol == 3.0 * seen["best"]
    assert sol.z[2] == 0.0 and abs(sol.z[0] - np.sqrt(2.0)) < 1e-8
    # without it the same solve fails: None, no point
    assert newton_correct(pmap, np.array([1.0, 1.2, 0.0]), None, 1e-10, 8, {}) is None
