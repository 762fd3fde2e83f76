"""An independent scipy integration of the compass walker's equations (closed-form
mass matrix, written here from the study's equations, not from jaxwalk) matches jaxwalk;
the same equations with a torso check the example walker of the "Your own walker"
page (`examples/torso.py`), one step of its gait with every switch of the step."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import compass_params, solve
from scipy.integrate import solve_ivp

import jaxwalk as jw
from jaxwalk.walkers import COMPASS as compass


def compass_rhs(p, gates, torso=False):
    """dy/dt of the compass walker (q = x, y, phi_L, phi_R) with the contacts of
    `gates` on; `torso`: the example's torso walker, a third body on the hip
    (its centre of mass c_t above the hip, q = ..., phi_T) held by a torsional
    spring-damper to each leg."""
    l, rho, m, M, b, rg = p["l"], p["rho"], p["m"], p["M"], p["b"], p["r_g"]
    k, c = p["k_c"], p["c_c"]
    mu_s, mu_d, v_s, v_d = p["mu_s"], p["mu_d"], p["v_s"], p["v_d"]
    gam, g = np.radians(p["slope_deg"]), p["g"]
    gvec = g * np.array([np.sin(gam), -np.cos(gam)])
    r = l - rho
    mt = M + 2 * m + (p["m_t"] if torso else 0.0)
    n = 5 if torso else 4

    def smoothstep(x, x0, y0, x1, y1):
        d = np.clip((x - x0) / (x1 - x0), 0, 1)
        return y0 + (y1 - y0) * d * d * (3 - 2 * d)

    def mu(v):
        if abs(v) < v_s:
            return smoothstep(v, -v_s, -mu_s, v_s, mu_s)
        return np.sign(v) * smoothstep(abs(v), v_s, mu_s, v_d, mu_d)

    # (mass, centre of mass below the hip along the body, inertia) per body
    bodies = [(m, b, m * rg * rg)] * 2
    if torso:
        bodies.append((p["m_t"], -p["c_t"], p["m_t"] * p["r_t"] ** 2))

    def f(t, y):
        q, qd = y[:n], y[n:]
        xd, yd = qd[:2]
        yh = q[1]
        mass = np.zeros((n, n))
        mass[0, 0] = mass[1, 1] = mt
        rhs = np.zeros(n)
        rhs[:2] = mt * gvec
        for i, (mi, bi, ji) in enumerate(bodies, start=2):
            ph, w = q[i], qd[i]
            mass[0, i] = mass[i, 0] = mi * bi * np.cos(ph)
            mass[1, i] = mass[i, 1] = mi * bi * np.sin(ph)
            mass[i, i] = mi * bi * bi + ji
            # centripetal terms of the body's centre of mass, and gravity on it
            rhs[0] += mi * bi * np.sin(ph) * w * w
            rhs[1] -= mi * bi * np.cos(ph) * w * w
            rhs[i] += mi * bi * (np.cos(ph) * gvec[0] + np.sin(ph) * gvec[1])
        if torso:  # tau = -k theta - c theta' on the torso, theta = phi_T - phi_leg
            for leg in (2, 3):
                tau = -p["k_t"] * (q[4] - q[leg]) - p["c_t_damp"] * (qd[4] - qd[leg])
                rhs[4] += tau
                rhs[leg] -= tau
        for i in (2, 3):
            ph, w = q[i], qd[i]
            if gates[i - 2]:
                # foot arc centre, its velocity, penetration and rolling slip
                cy = yh - r * np.cos(ph)
                vx = xd + r * np.cos(ph) * w
                vy = yd + r * np.sin(ph) * w
                delta = rho - cy
                if delta > 0:
                    fn = max(k * delta**1.5 + c * delta**1.5 * (-vy), 0.0)
                    ft = -mu(vx + rho * w) * fn
                    rhs[0] += ft
                    rhs[1] += fn
                    # moment about the hip of the force at the lowest arc point
                    rhs[i] += r * np.sin(ph) * fn + (r * np.cos(ph) + rho) * ft
        acc = np.linalg.solve(mass, rhs)
        return np.concatenate([qd, acc])

    return f


def foot_force(p, y, i, n):
    """Normal force on foot i (0 = left) at state y (the contact law above)."""
    r, rho = p["l"] - p["rho"], p["rho"]
    ph, w = y[2 + i], y[n + 2 + i]
    delta = rho - (y[1] - r * np.cos(ph))
    vy = y[n + 1] + r * np.sin(ph) * w
    return max(delta, 0.0) ** 1.5 * (p["k_c"] - p["c_c"] * vy) if delta > 0 else 0.0


@pytest.mark.parametrize("gates", [(1, 1), (1, 0)])
def test_compass_trajectory_matches_scipy(compass_cfg, gates):
    _matches_scipy(compass_cfg, gates, compass_params(smooth_depth=0.0, smooth_rate=0.0))


def test_point_feet_and_other_masses_match_scipy(compass_cfg):
    # The parameters every other test leaves at the study's values: point feet
    # (rho = 0), a heavier hip and legs, their centre of mass and gyration radius
    # moved. A model that ignored any of M, m, b, r_g or rho follows another path.
    p = compass_params(smooth_depth=0.0, smooth_rate=0.0, rho=0.0, M=10.0, m=5.0, b=0.25,
                       r_g=0.05)
    _matches_scipy(compass_cfg, (1, 1), p)


def _matches_scipy(compass_cfg, gates, p):
    model = compass.build(p)
    y0 = np.asarray(compass_cfg.initial_state())
    ts = np.linspace(0.0, 0.3, 41)  # as many times as the dynamics tests': their program
    ref = solve_ivp(compass_rhs(p, gates), (0, 0.3), y0, method="DOP853", t_eval=ts,
                    rtol=1e-11, atol=1e-12).y.T
    g = jw.Gates(contact=jnp.asarray(gates, float), actuator=jnp.zeros(0))
    got = np.asarray(solve(model, jnp.asarray(y0), g, ts))
    # Both solves are accurate to ~1e-9 over 0.3 s; the contact onset (delta^1.5)
    # costs a little accuracy, so compare to 1e-7 (positions in m, rates in 1/s).
    np.testing.assert_allclose(got, ref, atol=1e-7, rtol=0)
    assert np.ptp(ref[:, 0]) > 0.05  # the hip moved forward


def test_the_torso_example_walks_one_step_as_scipy_does():
    # The example walker of the "Your own walker" page on its gait: from a left
    # footfall of jaxwalk's rollout, scipy integrates the step with the switches
    # located as its events (the right foot's contact off at its foot-off, on again
    # once it is above the ground and ahead of the left foot, the step ending at
    # its foot-on); the step's period and the footfall state it ends in are
    # jaxwalk's next section.
    # (the static options are the config's: the program is the one the docs
    # page's test compiles, shared through the suite's compile cache)
    cfg = jw.load_config("examples/torso.toml", [
        "contact.smooth_depth=0.0", "contact.smooth_rate=0.0", "integrate.rtol=1e-10",
        "integrate.atol=1e-10", "integrate.t_max=2.5"])
    res = jw.simulate(cfg.model(), cfg.initial_state(), cfg.options)
    lead = np.asarray(res.section_lead)
    ts, ys = np.asarray(res.section_t), np.asarray(res.section_y)
    k = max(i for i in range(len(lead) - 1) if lead[i] == 0 and lead[i + 1] == 1)
    assert k >= 4  # a few steps on: near the gait
    p, th = cfg.params, cfg.options.force_threshold
    n = 5

    def leg_x(y, i):
        return y[0] + (p["l"] - p["rho"]) * np.sin(y[2 + i])

    def foot_off(t, y):
        return foot_force(p, y, 1, n) - th

    def above_and_ahead(t, y):
        r = p["l"] - p["rho"]
        clear = (y[1] - r * np.cos(y[3])) - p["rho"]  # lowest point of the right arc
        return min(clear, leg_x(y, 1) - leg_x(y, 0))

    def foot_on(t, y):
        return foot_force(p, y, 1, n) - th

    t, y = ts[k], ys[k]
    for gates, event, direction in (((1, 1), foot_off, -1),
                                    ((1, 0), above_and_ahead, 1),
                                    ((1, 1), foot_on, 1)):
        event.terminal, event.direction = True, direction
        sol = solve_ivp(compass_rhs(p, gates, torso=True), (t, t + 1.0), y,
                        method="DOP853", rtol=1e-12, atol=1e-12, events=event)
        assert sol.status == 1, event.__name__  # the event was reached
        t, y = sol.t_events[0][0], sol.y_events[0][0]
    # The step's switches are located by both to ~1e-10 s; the state's largest
    # difference measured 1e-?, its period's 1e-?
    # Both integrate at 1e-10 to 1e-12 and locate the switches to ~1e-12 s;
    # measured: the period to 5e-10 s, the state to 1e-8 (the rates just after
    # the landing foot's force onset; positions to 4e-11). Bounds 10 times that.
    assert abs((t - ts[k]) - (ts[k + 1] - ts[k])) < 5e-9
    np.testing.assert_allclose(ys[k + 1], y, atol=1e-7, rtol=0)
    assert ys[k + 1][0] - ys[k][0] > 0.15  # it stepped forward
