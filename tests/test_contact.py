"""Contact and friction laws against their formulas (the study's Hunt-Crossley normal force and regularised Coulomb friction)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import ContactLaw, Ground, friction_coefficient, normal_force


def law(**kw):
    base = dict(k_c=9.392e5, c_c=1.6879e7, mu_s=0.5, mu_d=0.4, v_s=0.01, v_d=0.02,
                smooth_depth=0.0, smooth_rate=0.0)
    base.update(kw)
    return ContactLaw(**{k: jnp.asarray(v, float) for k, v in base.items()})


def reference_normal(delta, rate, k, c):
    # F_n = max(k delta^1.5 + c delta^1.5 delta_dot, 0), zero for delta <= 0.
    d = np.maximum(delta, 0.0)
    return np.maximum(k * d**1.5 + c * d**1.5 * rate, 0.0)


def reference_step(x, x0, y0, x1, y1):
    d = np.clip((x - x0) / (x1 - x0), 0, 1)
    return y0 + (y1 - y0) * d**2 * (3 - 2 * d)


def reference_mu(v, mu_s, mu_d, v_s, v_d):
    v = np.asarray(v)
    inner = reference_step(v, -v_s, -mu_s, v_s, mu_s)
    outer = np.sign(v) * reference_step(np.abs(v), v_s, mu_s, v_d, mu_d)
    return np.where(np.abs(v) < v_s, inner, outer)


def test_normal_force_matches_formula():
    lw = law()
    rng = np.random.default_rng(1)
    delta = rng.uniform(-3e-3, 3e-3, 500)
    rate = rng.uniform(-0.3, 0.3, 500)
    got = np.asarray(jax.jit(normal_force)(delta, rate, lw))
    want = reference_normal(delta, rate, 9.392e5, 1.6879e7)
    # Same arithmetic in another order: agreement to rounding.
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert np.all(got[delta <= 0] == 0.0)
    # The force vanishes when separating faster than k/c.
    assert float(normal_force(1e-3, -1.1 * 9.392e5 / 1.6879e7, lw)) == 0.0


def test_normal_force_without_damping():
    lw = law(c_c=0.0)
    np.testing.assert_allclose(
        float(normal_force(2e-3, -5.0, lw)), 9.392e5 * 2e-3**1.5, rtol=1e-13
    )


def test_friction_curve_against_formula_and_its_properties():
    lw = law()
    v = np.linspace(-0.05, 0.05, 20001)
    mu = np.asarray(jax.jit(friction_coefficient)(v, lw))
    np.testing.assert_allclose(mu, reference_mu(v, 0.5, 0.4, 0.01, 0.02), atol=1e-14)
    # Odd, zero at zero slip, mu_s at v_s, mu_d from v_d on.
    np.testing.assert_allclose(mu, -mu[::-1], atol=1e-14)
    assert float(friction_coefficient(0.0, lw)) == 0.0
    np.testing.assert_allclose(float(friction_coefficient(0.01, lw)), 0.5, atol=1e-14)
    np.testing.assert_allclose(float(friction_coefficient(-0.01, lw)), -0.5, atol=1e-14)
    np.testing.assert_allclose(np.asarray(friction_coefficient(jnp.array([0.02, 0.05, 3.0]), lw)), 0.4, atol=1e-14)
    # Continuous: on a grid of 5e-6 m/s the largest jump is bounded by the
    # steepest slope of the curve (1.5 mu_s / v_s) times the spacing.
    assert np.max(np.abs(np.diff(mu))) <= 1.5 * 0.5 / 0.01 * 5e-6 * 1.0001
    # The peak is mu_s, at |v| = v_s.
    assert np.isclose(np.max(mu), 0.5) and np.isclose(v[np.argmax(mu)], 0.01, atol=1e-5)


def test_smoothing_width_effect():
    # Smoothing moves the force only inside the band and by at most the ramp's
    # offset: delta_eff - delta <= w/8 (at delta = 0), so |dF| <= k ((w/8)^1.5).
    w = 1e-5
    exact, smooth = law(), law(smooth_depth=w, smooth_rate=1e-4)
    delta = np.linspace(-5e-5, 5e-5, 2001)
    fe = np.asarray(normal_force(delta, 0.0, exact))
    fs = np.asarray(normal_force(delta, 0.0, smooth))
    assert np.all(fs[delta <= -w / 2] == 0.0)
    np.testing.assert_allclose(fs[delta >= w / 2], fe[delta >= w / 2], rtol=1e-12)
    assert np.max(np.abs(fs - fe)) <= 9.392e5 * (w / 2) ** 1.5 + 1e-12
    # Derivatives through the smoothed law are finite and continuous at the kink
    # of the clip (k + c * rate = 0).
    rate0 = -9.392e5 / 1.6879e7
    g = jax.vmap(jax.grad(lambda r: normal_force(1e-3, r, smooth)))(
        jnp.linspace(rate0 - 1e-6, rate0 + 1e-6, 201)
    )
    assert np.all(np.isfinite(g)) and np.max(np.abs(np.diff(np.asarray(g)))) < 0.05 * np.max(np.abs(g))


def test_step_block_edges_follow_the_cubic():
    # the block's edges, w = 1e-3 wide: the cubic D^2 (3 - 2D), D = (x - x0)/w + 1/2,
    # written out: 0 at x0 - w/2, 5/32 at x0 - w/4, 1/2 at x0, 27/32 at x0 + w/4, 1
    # at x0 + w/2 (and mirrored at x1). A sharp step in place of the smoothing
    # (or a width read as a half-width) fails at every inner sample.
    w, h0, x0, x1 = 1e-3, 0.02, 1.0, 2.0
    gr = Ground(slope=jnp.asarray(0.0), gravity=jnp.asarray(9.81),
                step_height=jnp.asarray(h0), step_x0=jnp.asarray(x0),
                step_x1=jnp.asarray(x1), edge_width=jnp.asarray(w))
    frac = np.array([0.0, 5 / 32, 0.5, 27 / 32, 1.0])
    at = np.array([-w / 2, -w / 4, 0.0, w / 4, w / 2])
    np.testing.assert_allclose(np.asarray(gr.height(jnp.asarray(x0 + at))), h0 * frac,
                               rtol=1e-12, atol=1e-17)
    np.testing.assert_allclose(np.asarray(gr.height(jnp.asarray(x1 - at))), h0 * frac,
                               rtol=1e-12, atol=1e-17)


@pytest.mark.parametrize("edge", [0.0, 1e-3])
def test_ground_with_step_block(edge):
    gr = Ground(slope=jnp.asarray(0.1), gravity=jnp.asarray(9.81),
                step_height=jnp.asarray(0.02), step_x0=jnp.asarray(1.0),
                step_x1=jnp.asarray(2.0), edge_width=jnp.asarray(edge))
    h = np.asarray(gr.height(jnp.array([0.5, 0.99, 1.01, 1.5, 1.99, 2.01, 3.0])))
    np.testing.assert_allclose(h, [0, 0, 0.02, 0.02, 0.02, 0, 0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(gr.gravity_vector()),
                               9.81 * np.array([np.sin(0.1), -np.cos(0.1)]), rtol=1e-15)
