"""Equations of motion: mass matrix against autodiff of the kinetic energy, energy
conservation, and convergence with step size."""

import jax
import jax.numpy as jnp
import numpy as np
from helpers import compass_params, gates, solve

import jaxwalk as jw
from jaxwalk import HIP, ModelBuilder
from jaxwalk.internal import contact_law, contact_state, ground
from jaxwalk.walkers import COMPASS as compass


def test_mass_matrix_is_hessian_of_kinetic_energy():
    # Reference: T(q, qd) from the point velocities, written directly with the
    # compass geometry; M = d^2 T / d qd^2 by autodiff.
    p = compass_params()
    model = compass.build(p)
    m, M, b, rg = p["m"], p["M"], p["b"], p["r_g"]

    def kinetic(q, qd):
        hip_v = qd[:2]
        t = 0.5 * M * hip_v @ hip_v
        for i in (2, 3):
            v = hip_v + b * qd[i] * jnp.array([jnp.cos(q[i]), jnp.sin(q[i])])
            t = t + 0.5 * m * v @ v + 0.5 * m * rg**2 * qd[i] ** 2
        return t

    assert_mass_matrix_is_hessian(model, kinetic, n_q=4, samples=5, seed=0, tol=1e-13)


def assert_mass_matrix_is_hessian(model, kinetic, n_q, samples, seed, tol):
    """M(q) against d^2 T / d qd^2 at random q. Both are sums of the same few
    products: agreement to rounding (`tol`, a few ulps of the largest entry)."""
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        q = jnp.asarray(rng.normal(size=n_q))
        ref = jax.hessian(kinetic, argnums=1)(q, jnp.zeros(n_q))
        np.testing.assert_allclose(np.asarray(jw.mass_matrix(model, q)), ref, rtol=tol,
                                   atol=tol)


def chain_model():
    # A three-body tree (a leg with a knee and a foot) with a lumped mass on the
    # shank, to exercise joints below the hip.
    b = ModelBuilder("chain")
    thigh = b.body("thigh", mass=3.0, com=(0.0, -0.2), inertia=0.05)
    shank = b.body("shank", parent=thigh, attach=(0.0, -0.4), mass=2.0, com=(0.01, -0.18), inertia=0.03)
    foot = b.body("foot", parent=shank, attach=(0.0, -0.42), mass=0.8, com=(0.04, -0.02), inertia=0.004)
    other = b.body("other", mass=5.0, com=(0.0, -0.35), inertia=0.2)
    b.lumped(shank, mass=0.5, pos=(0.02, -0.1))
    b.lumped(HIP, mass=10.0)
    b.torsion(thigh, other, k=40.0, theta0=0.1)
    b.torsion(shank, thigh, k=60.0, c=0.0, theta0=-0.2)
    b.torsion(foot, shank, k=80.0, theta0=0.3)
    b.contact(foot, pos=(-0.05, -0.05), foot="left")
    b.contact(foot, pos=(0.13, -0.05), foot="left")
    b.contact(other, pos=(0.0, -0.75), radius=0.05, foot="right")
    p = compass_params(k_c=1e6, c_c=0.0, mu_s=0.0, mu_d=0.0, smooth_depth=0.0, smooth_rate=0.0)
    return b.build(law=contact_law(p), ground=ground(p), ref_length=0.8)


def test_mass_matrix_of_a_tree_against_autodiff():
    model = chain_model()

    def positions(q):
        # Reference kinematics written with rotation matrices.
        def rot(a):
            return jnp.array([[jnp.cos(a), -jnp.sin(a)], [jnp.sin(a), jnp.cos(a)]])

        hip = q[:2]
        th, sh, ft, ot = q[2], q[3], q[4], q[5]
        knee = hip + rot(th) @ jnp.array([0.0, -0.4])
        ankle = knee + rot(sh) @ jnp.array([0.0, -0.42])
        return [
            (3.0, hip + rot(th) @ jnp.array([0.0, -0.2]), 0.05, 2),
            (2.0, knee + rot(sh) @ jnp.array([0.01, -0.18]), 0.03, 3),
            (0.8, ankle + rot(ft) @ jnp.array([0.04, -0.02]), 0.004, 4),
            (5.0, hip + rot(ot) @ jnp.array([0.0, -0.35]), 0.2, 5),
            (0.5, knee + rot(sh) @ jnp.array([0.02, -0.1]), 0.0, 3),
            (10.0, hip, 0.0, 2),
        ]

    def kinetic(q, qd):
        t = 0.0
        vels = jax.jvp(lambda q_: jnp.stack([pp for _, pp, _, _ in positions(q_)]), (q,), (qd,))[1]
        for k, (m, _, inertia, i) in enumerate(positions(q)):
            t = t + 0.5 * m * vels[k] @ vels[k] + 0.5 * inertia * qd[i] ** 2
        return t

    assert_mass_matrix_is_hessian(model, kinetic, n_q=6, samples=3, seed=3, tol=1e-12)


def energy_drift(model, y0, g, t_end=2.0):
    ts = np.linspace(0.0, t_end, 41)
    ys = solve(model, y0, g, ts, rtol=1e-12, atol=1e-12)
    e = np.array([float(jw.total_energy(model, y, g)) for y in ys])
    return np.max(np.abs(e - e[0])) / max(abs(e[0]), 1.0), e


def test_energy_conserved_in_free_motion():
    # No ground (contacts off), no damping: the compass walker and the spring
    # tree tumble for 2 s. Dopri8 at 1e-12 keeps the energy to ~1e-10 relative;
    # 1e-8 leaves room for rounding over ~1e4 steps.
    p = compass_params()
    model = compass.build(p)
    y0 = jnp.array([0.0, 1.0, 0.4, -0.3, 0.5, 2.0, 3.0, -4.0])
    drift, _ = energy_drift(model, y0, gates(model, 0.0))
    assert drift < 1e-8
    tree = chain_model()
    y0 = jnp.array([0.0, 2.0, 0.3, -0.2, 0.5, 0.1, 1.0, 0.5, -2.0, 3.0, 1.0, -1.0])
    drift, _ = energy_drift(tree, y0, gates(tree, 0.0))
    assert drift < 1e-8


def test_dropped_walker_keeps_energy_with_spring_only_contact():
    # c_c = 0 and no friction: the Hunt-Crossley force is conservative with the
    # potential k delta^2.5 / 2.5, so gravity + kinetic + contact energy stays put
    # through the bounces (unsmoothed law; the onset is only C1, so the tolerance
    # is looser than in free flight: 1e-7 relative).
    p = compass_params(c_c=0.0, mu_s=0.0, mu_d=0.0, smooth_depth=0.0, smooth_rate=0.0,
                       slope_deg=0.0)
    model = compass.build(p)
    y0 = jnp.array([0.0, 0.45, 0.2, -0.2, 0.1, 0.0, 0.5, -0.5])
    drift, e = energy_drift(model, y0, gates(model, 1.0), t_end=1.0)
    ys = solve(model, y0, gates(model, 1.0), np.linspace(0, 1.0, 401))
    depth = [float(np.max(np.asarray(contact_state(model, y[:4], y[4:], gates(model)).depth))) for y in ys]
    assert max(depth) > 1e-4  # it did hit the ground
    assert drift < 1e-7


def test_fixed_step_convergence_order():
    # Dopri5 at fixed steps on a smooth stretch (the compass walker tumbling with
    # its contacts off): the error against a tight reference falls as h^5. The
    # fitted order must lie in [4.5, 5.5].
    model = compass.build(compass_params())
    g = gates(model, 0.0)
    y0 = jnp.array([0.0, 1.0, 0.4, -0.3, 0.5, 2.0, 3.0, -4.0])
    ts = np.linspace(0.0, 0.4, 41)  # the free-motion test's program; the end is read
    ref = solve(model, y0, g, ts, rtol=1e-13, atol=1e-13)[-1]
    hs = np.array([4e-2, 2e-2, 1e-2, 5e-3])
    errs = [float(jnp.max(jnp.abs(solve(model, y0, g, ts, dt=h)[-1] - ref))) for h in hs]
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 4.5 <= order <= 5.5, (errs, order)


def test_compass_reduced_initial_state():
    # The reduced start (theta_h, omega_R, omega_L) solved by Newton: the right
    # foot at the depth where its elastic force carries the weight's normal part,
    # the left foot just touching, the hip angle as given and the right foot's
    # contact point at rest. Tolerances: the root is solved to 1e-13 in metres;
    # the force balance is relative to the weight (k_c d^1.5 at d ~ 2.4e-3 m).
    cfg = jw.load_config("configs/compass.toml")
    model, y = cfg.model(), cfg.initial_state()
    info = contact_state(model, y[:4], y[4:], gates(model))
    weight = float(model.total_mass) * 9.81 * np.cos(np.radians(2.05))
    np.testing.assert_allclose(float(info.depth[0]), 0.0, atol=1e-12)
    np.testing.assert_allclose(9.392e5 * float(info.depth[1]) ** 1.5, weight, rtol=1e-9)
    np.testing.assert_allclose(float(y[2] - y[3]), cfg.initial["theta_h"], atol=1e-14)
    assert abs(float(info.slip[1])) < 1e-12 and abs(float(info.depth_rate[1])) < 1e-12
    np.testing.assert_allclose(float(y[6]), cfg.initial["omega_left_leg"], atol=0)
    np.testing.assert_allclose(float(y[7]), cfg.initial["omega_right_leg"], atol=0)


def test_newton_root_against_closed_forms():
    # jaxwalk.internal.solve_root (the walkers' Newton), batched: the scalar root
    # of cos(y) = y (the Dottie number) and the vector root of (y0^2 + y1^2 - 4,
    # y0 - y1) at (sqrt 2, sqrt 2), to the solver's 1e-13; a start with no root
    # nearby (y^2 + 1) keeps a finite last iterate and does not raise; a NaN start
    # stays NaN.
    from jaxwalk.internal import solve_root

    dottie = 0.7390851332151607
    ys = jax.vmap(lambda y0: solve_root(lambda y, _: jnp.cos(y) - y, y0))(
        jnp.array([0.0, 0.5, 1.0, 2.0]))
    np.testing.assert_allclose(np.asarray(ys), dottie, rtol=0, atol=1e-13)

    def circle(y, _):
        return jnp.stack([y[0] ** 2 + y[1] ** 2 - 4.0, y[0] - y[1]])

    y = solve_root(circle, jnp.array([1.0, 2.0]))
    np.testing.assert_allclose(np.asarray(y), np.sqrt(2.0), rtol=0, atol=1e-13)
    stuck = solve_root(lambda y, _: y**2 + 1.0, jnp.asarray(0.5))
    assert np.isfinite(float(stuck))
    assert np.isnan(float(solve_root(lambda y, _: jnp.cos(y) - y, jnp.nan)))
