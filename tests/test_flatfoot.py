"""The flat-foot compliant-ankle walker: reduced initial state, forces at rest,
energy with conservative settings, and a few steps of walking."""

import dataclasses

import jax.numpy as jnp
import numpy as np
from helpers import gates, solve

import jaxwalk as jw
from jaxwalk import load_config
from jaxwalk.internal import contact_state


def test_reduced_initial_state_construction():
    cfg = load_config("configs/flatfoot.toml")
    model, y = cfg.model(), cfg.initial_state()
    q, qd = y[:6], y[6:]
    info = contact_state(model, q, qd, gates(model))
    weight = float(model.total_mass) * 9.81 * np.cos(np.radians(1.567))
    # left heel just touching, the right foot carrying the weight (elastic part)
    np.testing.assert_allclose(float(info.depth[0]), 0.0, atol=1e-12)
    elastic = 1e6 * np.maximum(np.asarray(info.depth[2:]), 0) ** 1.5
    np.testing.assert_allclose(elastic.sum(), weight, rtol=1e-9)
    # left ankle at equilibrium, right ankle as given, left foot turns with its leg
    np.testing.assert_allclose(float(np.pi / 2 + q[2] - q[4]), np.radians(95.0), atol=1e-12)
    np.testing.assert_allclose(float(np.pi / 2 + q[3] - q[5]), np.radians(85.0), atol=1e-12)
    assert float(qd[2]) == float(qd[4])
    np.testing.assert_allclose(float(q[2] - q[3]), cfg.initial["theta_h"], atol=1e-12)
    # the right foot's loaded point does not move
    low = 2 + int(np.argmax(np.asarray(info.depth[2:])))
    assert abs(float(info.slip[low])) < 1e-12 and abs(float(info.depth_rate[low])) < 1e-12


def test_contact_forces_at_rest_balance_the_weight():
    # Standing on level ground, legs upright, feet flat, at the depth where the
    # four elastic contact forces carry the weight, at rest: the normal forces sum
    # to the weight, there is no friction, and the dynamics give the centre of
    # mass no vertical acceleration ((M qdd)_y = sum of m_k a_k,y = net force).
    cfg = load_config("configs/flatfoot.toml", ["ground.slope_deg=0"])
    model = cfg.model()
    weight = float(model.total_mass) * 9.81
    depth = (weight / 4 / 1e6) ** (2 / 3)
    q = jnp.array([0.0, 0.8276 + 0.05 - depth, 0.0, 0.0, 0.0, 0.0])
    qd = jnp.zeros(6)
    info = contact_state(model, q, qd, gates(model))
    np.testing.assert_allclose(np.asarray(info.depth), depth, rtol=1e-12)
    np.testing.assert_allclose(float(jnp.sum(info.normal)), weight, rtol=1e-12)
    assert float(jnp.max(jnp.abs(info.friction))) == 0.0
    qdd, _ = jw.accelerations(model, q, qd, gates(model))
    a_cm_y = (jw.mass_matrix(model, q) @ qdd)[1] / float(model.total_mass)
    assert abs(float(a_cm_y)) < 1e-10


def test_energy_conserved_with_conservative_settings():
    # No ankle damping (k_a only, c_a forced to 0 through the model arrays), no
    # contact damping or friction, unsmoothed law: the walker drops onto the ground
    # and its total energy, contact springs included, stays put.
    cfg = load_config("configs/flatfoot.toml", [
        "contact.c_c=0", "contact.mu_s=0", "contact.mu_d=0", "contact.smooth_depth=0",
        "contact.smooth_rate=0"])
    model = cfg.model()
    model = dataclasses.replace(model, torsion_c=jnp.zeros_like(model.torsion_c))
    y0 = cfg.initial_state().at[1].add(0.01)
    g = gates(model)
    ts = np.linspace(0.0, 1.0, 21)
    ys = solve(model, y0, g, ts, rtol=1e-12, atol=1e-12)
    e = np.array([float(jw.total_energy(model, y, g)) for y in ys])
    # 1e-7 relative: the contact onset (delta^1.5) is only C1.
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-7


def test_flatfoot_walks():
    cfg = load_config("configs/flatfoot.toml", [
        "initial.omega_right_foot=-0.5", "initial.omega_right_leg=-1.8333",
        "initial.omega_left_leg=-1.8333", "initial.theta_h=0.6545",
        "integrate.t_max=3.2", "integrate.dt_max=1e-3"])
    r = jw.simulate(cfg.model(), cfg.initial_state(), cfg.options)
    n = int(r.n_steps)
    assert jw.OUTCOME_NAMES[int(r.outcome)] == "walking" and n >= 5
    # Half of the study's 1.25 m / 1 s gait cycle per step.
    np.testing.assert_allclose(np.asarray(r.step_length)[n], 0.625, rtol=0.01)
    np.testing.assert_allclose(np.asarray(r.step_period)[n], 0.5, rtol=0.01)
