"""An independent scipy integration of the compass walker's equations (closed-form
mass matrix, written here from the study's equations, not from jaxwalk) matches jaxwalk."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import compass_params, solve
from scipy.integrate import solve_ivp

import jaxwalk as jw
from jaxwalk.walkers import COMPASS as compass


def compass_rhs(p, gates):
    l, rho, m, M, b, rg = p["l"], p["rho"], p["m"], p["M"], p["b"], p["r_g"]
    k, c = p["k_c"], p["c_c"]
    mu_s, mu_d, v_s, v_d = p["mu_s"], p["mu_d"], p["v_s"], p["v_d"]
    gam, g = np.radians(p["slope_deg"]), p["g"]
    gvec = g * np.array([np.sin(gam), -np.cos(gam)])
    r = l - rho
    mt = M + 2 * m

    def smoothstep(x, x0, y0, x1, y1):
        d = np.clip((x - x0) / (x1 - x0), 0, 1)
        return y0 + (y1 - y0) * d * d * (3 - 2 * d)

    def mu(v):
        if abs(v) < v_s:
            return smoothstep(v, -v_s, -mu_s, v_s, mu_s)
        return np.sign(v) * smoothstep(abs(v), v_s, mu_s, v_d, mu_d)

    def f(t, y):
        x, yh, p1, p2, xd, yd, w1, w2 = y
        mass = np.zeros((4, 4))
        mass[0, 0] = mass[1, 1] = mt
        for i, ph in ((2, p1), (3, p2)):
            mass[0, i] = mass[i, 0] = m * b * np.cos(ph)
            mass[1, i] = mass[i, 1] = m * b * np.sin(ph)
            mass[i, i] = m * b * b + m * rg * rg
        rhs = np.zeros(4)
        rhs[:2] = mt * gvec
        for i, ph, w in ((2, p1, w1), (3, p2, w2)):
            # centripetal terms of the leg centre of mass, and gravity on the leg
            rhs[0] += m * b * np.sin(ph) * w * w
            rhs[1] -= m * b * np.cos(ph) * w * w
            rhs[i] += m * b * (np.cos(ph) * gvec[0] + np.sin(ph) * gvec[1])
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
        return np.concatenate([y[4:], acc])

    return f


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
