"""The unrolled and looped Runge-Kutta steps against diffrax's own step, the exactness of the
barrier that keeps shared subexpressions from being recomputed, and the
written-out Cholesky solve against LAPACK's."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import compass_params, gates

import jaxwalk as jw
from jaxwalk.internal import (
    BACK_SUBSTITUTION_KEPT_FROM,
    StageLoop,
    Unrolled,
    cholesky_solve,
    materialize,
)
from jaxwalk.walkers import COMPASS as compass


def _compass_step_problem():
    """The compass walker's vector field as a diffrax term, a state in its swing
    and its gates (both contacts on): what the step tests integrate."""
    model = compass.build(compass_params())
    term = diffrax.ODETerm(lambda t, y, a: jw.vector_field(model, y, a))
    y = jnp.array([0.0, 0.49, 0.25, -0.25, 0.4, -0.05, -1.2, -1.9])
    return term, y, gates(model)


@pytest.mark.parametrize("layout", [Unrolled, StageLoop])
@pytest.mark.parametrize("solver", [diffrax.Dopri5, diffrax.Tsit5, diffrax.Bosh3])
def test_unrolled_and_looped_steps_match_diffrax(solver, layout):
    # Reference: diffrax's step of the same tableau (its own loop over the
    # stages). Each layout sums the stage increments in another order, so they
    # agree to rounding: 1e-12 relative to the size of the state and of the
    # increments (a coefficient off by 1e-9, or one stage's row shifted, fails).
    term, y, g = _compass_step_problem()
    base, un = solver(), layout(solver())
    sb, su = base.init(term, 0.0, 1e-3, y, g), un.init(term, 0.0, 1e-3, y, g)
    yb = yu = y
    for k in range(4):
        t0, t1 = k * 1e-3, (k + 1) * 1e-3
        rb = base.step(term, t0, t1, yb, g, sb, False)
        ru = un.step(term, t0, t1, yu, g, su, False)
        scale = float(jnp.max(jnp.abs(rb[2]["k"])))
        np.testing.assert_allclose(ru[0], rb[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(ru[1], rb[1], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(ru[2]["k"], rb[2]["k"], rtol=0, atol=1e-12 * scale)
        ib = base.interpolation_cls(t0=t0, t1=t1, **rb[2]).evaluate(t0 + 0.37e-3)
        iu = un.interpolation_cls(t0=t0, t1=t1, **ru[2]).evaluate(t0 + 0.37e-3)
        np.testing.assert_allclose(iu, ib, rtol=0, atol=1e-12)
        yb, sb, yu, su = rb[0], rb[3], ru[0], ru[3]
    # After a jump the first stage is re-evaluated: a stale state gives the same
    # step as a fresh one.
    stale = jnp.full_like(su, 1e3)
    fresh = un.step(term, 0.0, 1e-3, y, g, un.init(term, 0.0, 1e-3, y, g), False)[0]
    jumped = un.step(term, 0.0, 1e-3, y, g, stale, jnp.asarray(True))[0]
    np.testing.assert_array_equal(jumped, fresh)


@pytest.mark.parametrize("solver", [diffrax.Dopri5, diffrax.Bosh3])
def test_the_stage_loop_steps_as_the_unrolled_stages_do(solver):
    # The loop sums each stage's combination in the unrolled order, its zero
    # coefficients adding exact zeros: compiled, the two layouts step to the same
    # states bit for bit here. The stages and the error estimate (a
    # cancellation, ~1e-19 here) may round apart where XLA fuses their products
    # differently: within 1e-15 of the stages' size (measured 1.4e-20 and
    # 3.2e-20 absolute, 3e-17 of it); through the step-size controller such last
    # bits can move a rollout's. Summed in another order (a dot product of the
    # tableau's row with the stages), the states differ in their last bits.
    term, y, g = _compass_step_problem()

    def steps(layout):
        s = layout(solver())

        @jax.jit
        def run(y):
            f = s.init(term, 0.0, 1e-3, y, g)
            out = []
            for k in range(3):
                y1, err, dense, f, _ = s.step(term, k * 1e-3, (k + 1) * 1e-3, y, g, f, False)
                out.append((y1, err, dense["k"]))
                y = y1
            return out

        return jax.device_get(run(y))

    for (ya, ea, ka), (yb, eb, kb) in zip(steps(Unrolled), steps(StageLoop)):
        np.testing.assert_array_equal(ya, yb)
        scale = float(np.abs(ka).max())
        np.testing.assert_allclose(kb, ka, rtol=0, atol=1e-15 * scale)
        np.testing.assert_allclose(eb, ea, rtol=0, atol=1e-15 * scale)


def test_materialize_is_exact():
    # The scalars come back as they went in, bit for bit, also under vmap, for
    # values of very different magnitude, a signed zero and non-finite values, each
    # in its own cell and leaving its neighbours alone.
    rng = np.random.default_rng(0)
    n = 19
    x = rng.normal(size=(16, n)) * 10.0 ** rng.integers(-200, 200, size=(16, n))
    x[3, 5], x[7, 0], x[7, 1], x[9, 2] = np.inf, np.nan, -np.inf, -0.0

    def f(row):
        a, (b, c) = materialize((row[0], [row[1], tuple(row[i] for i in range(2, n))]))
        return jnp.stack([a, b, *c])

    out = np.asarray(jax.jit(jax.vmap(f))(jnp.asarray(x)))
    np.testing.assert_array_equal(out, x)
    assert np.signbit(out[9, 2])


@pytest.mark.parametrize("n", [2, 4, BACK_SUBSTITUTION_KEPT_FROM, 8, 11])
def test_cholesky_solve_matches_lapack(n):
    # Reference: numpy's LAPACK solve of the same symmetric positive definite
    # systems, on both sides of the size from which the back substitution keeps
    # its results. The matrices are R R^T + n I with R standard normal: condition
    # numbers below ~50, so the two solves agree to ~50 * n * eps of the solution;
    # 1e-12 relative leaves a factor of ten. A NaN in one cell's right-hand side
    # stays in that cell.
    rng = np.random.default_rng(n)
    r = rng.normal(size=(32, n, n))
    a = r @ np.swapaxes(r, 1, 2) + n * np.eye(n)
    b = rng.normal(size=(32, n))
    b[5, n - 1] = np.nan
    x = np.asarray(jax.jit(jax.vmap(cholesky_solve))(jnp.asarray(a), jnp.asarray(b)))
    ok = np.arange(32) != 5
    ref = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    scale = np.abs(ref).max(1, keepdims=True)
    np.testing.assert_array_less(np.abs(x[ok] - ref) / scale, 1e-12)
    assert np.isnan(x[5]).all()
