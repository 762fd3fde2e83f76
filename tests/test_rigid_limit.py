"""Rigid limit: the point-foot compass walker on very stiff contact approaches the
classic rigid-impact compass gait (Goswami, Thuilot & Espiau 1998; Garcia et al.
1998), computed here independently: hybrid dynamics of the stance/swing pendulums
in closed form, a plastic impact by momentum balance, and a fixed point by Newton
(scipy) on the impact-to-impact map."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import jaxwalk as jw
from jaxwalk import config_fixed_point
from jaxwalk.internal import config_from_dict

L, M_HIP, M_LEG, B, GAMMA = 1.0, 10.0, 5.0, 0.5, np.radians(3.0)
G = 9.81


def swing_rhs(t, s):
    # Absolute angles from the slope normal; phi1 stance (foot pinned at the
    # origin), phi2 swing; legs are point masses M_LEG at B from the hip.
    p1, p2, w1, w2 = s
    d = p1 - p2
    m11 = M_HIP * L**2 + M_LEG * (L - B) ** 2 + M_LEG * L**2
    m22 = M_LEG * B**2
    m12 = -M_LEG * L * B * np.cos(d)
    h = M_LEG * L * B * np.sin(d)
    v1 = -G * (M_HIP * L + M_LEG * (2 * L - B)) * np.sin(p1 - GAMMA)
    v2 = G * M_LEG * B * np.sin(p2 - GAMMA)
    rhs = np.array([h * w2**2 - v1, -h * w1**2 - v2])
    acc = np.linalg.solve(np.array([[m11, m12], [m12, m22]]), rhs)
    return [w1, w2, acc[0], acc[1]]


def heel_strike(t, s):
    # swing foot on the slope (phi2 = -phi1), coming down: phi1 + phi2 falls to 0
    return s[0] + s[1]


heel_strike.direction = -1


def impact(s):
    """Plastic impact of the swing foot, the old stance foot leaving: solve
    M (qd+ - qd-) = J^T Lambda, J qd+ = 0 on the floating coordinates."""
    p1, p2, w1, w2 = s
    hip_v = np.array([-L * np.cos(p1) * w1, -L * np.sin(p1) * w1])
    qd = np.array([*hip_v, w1, w2])
    mt = M_HIP + 2 * M_LEG
    mass = np.zeros((4, 4))
    mass[0, 0] = mass[1, 1] = mt
    for i, ph in ((2, p1), (3, p2)):
        mass[0, i] = mass[i, 0] = M_LEG * B * np.cos(ph)
        mass[1, i] = mass[i, 1] = M_LEG * B * np.sin(ph)
        mass[i, i] = M_LEG * B**2
    jac = np.zeros((2, 4))
    jac[0, 0] = jac[1, 1] = 1.0
    jac[0, 3] = L * np.cos(p2)
    jac[1, 3] = L * np.sin(p2)
    kkt = np.block([[mass, -jac.T], [jac, np.zeros((2, 2))]])
    post = np.linalg.solve(kkt, np.concatenate([mass @ qd, np.zeros(2)]))[:4]
    return np.array([p2, p1, post[3], post[2]])  # relabel: the swing leg now stands


def stride(x):
    """Post-impact (phi1, w1, w2) -> next post-impact state, the step time and the
    pre-impact state."""
    p1, w1, w2 = x
    sol = solve_ivp(swing_rhs, (0, 3), [p1, -p1, w1, w2], events=heel_strike,
                    rtol=1e-12, atol=1e-12, dense_output=True)
    # the first crossing after mid-stance (the swing foot scuffs there: ignored)
    t_hit = next(t for t in sol.t_events[0] if sol.sol(t)[0] < -0.05)
    pre = sol.sol(t_hit)
    post = impact(pre)
    return np.array([post[0], post[2], post[3]]), float(t_hit), pre


@pytest.fixture(scope="module")
def rigid_gait():
    x = np.array([0.27, -1.09, -0.38])
    for _ in range(5):  # the gait is stable: iterate to get near, then Newton
        x = stride(x)[0]
    x = fsolve(lambda z: stride(z)[0] - z, x, xtol=1e-12)
    _, period, pre = stride(x)
    return x, period, pre


def stiff_config(pre, k_c):
    """The jaxwalk point-foot compass on contact stiffness k_c, started from the
    rigid gait's pre-impact state."""
    p1, p2, w1, w2 = pre  # just before heel strike: jaxwalk's section (foot-on)
    weight = (M_HIP + 2 * M_LEG) * G * np.cos(GAMMA)
    delta_w = (weight / k_c) ** (2 / 3)
    # jaxwalk: left = landing (the rigid swing leg), right = stance; hip placed
    # so the stance foot carries the weight.
    q = [-L * np.sin(p1), L * np.cos(p1) - delta_w, p2, p1]
    qd = [-L * np.cos(p1) * w1, -L * np.sin(p1) * w1, w2, w1]
    cfg = config_from_dict({
        "walker": {"type": "compass"},
        "params": {"l": L, "rho": 0.0, "m": M_LEG, "M": M_HIP, "b": B, "r_g": 0.0},
        # Stiff, strongly damped contact: a nearly plastic, nearly rigid impact.
        # Friction high enough that the feet never slip.
        "contact": {"k_c": k_c, "c_c": 50.0 * k_c, "mu_s": 3.0, "mu_d": 2.9,
                    "smooth_depth": 0.0, "smooth_rate": 0.0},
        "ground": {"slope_deg": 3.0},
        "initial": {"q": q, "qd": qd},
        "integrate": {"t_max": 12.0, "rtol": 1e-7, "atol": 1e-7, "dt_max": 1e-3},
        "periodicity": {"eps": 1e-5},
    })
    return cfg


def stiff_gait(pre, k_c):
    """The stiff gait's (period, length) from a rollout."""
    cfg = stiff_config(pre, k_c)
    res = jw.simulate(cfg.model(), cfg.initial_state(), cfg.options)
    assert jw.OUTCOME_NAMES[int(res.outcome)] == "periodic"
    return float(res.gait_period), float(res.gait_length)


def test_stiff_point_foot_compass_approaches_rigid_gait(rigid_gait):
    x, period, pre = rigid_gait
    length = 2 * L * np.sin(abs(pre[0]))  # distance between the feet at impact
    soft = stiff_gait(pre, 1e7)
    stiff = stiff_gait(pre, 1e8)
    # On k_c = 1e8 the contact still adds a double support of a few ms and a
    # penetration of delta_w = 0.17 mm: measured 0.43 % longer period, 0.015 %
    # longer step. Bounds: 1 % on the period, 0.1 % on the length.
    np.testing.assert_allclose(stiff[0], period, rtol=1e-2)
    np.testing.assert_allclose(stiff[1], length, rtol=1e-3)
    # And the gap closes as the contact stiffens (tenfold here).
    assert abs(stiff[0] - period) < abs(soft[0] - period)
    assert abs(stiff[1] - length) < abs(soft[1] - length)


def _rigid_pair(x):
    """The rigid gait's dominant multipliers: eigenvalues of the impact-to-impact
    map's Jacobian (3 x 3: phi1, w1, w2 after impact) by central differences of
    the scipy integration (rtol 1e-12: differences of 1e-6 are exact to ~1e-6),
    the one of positive imaginary part. Measured: -0.200 +- 0.544j (modulus
    0.580) and 0.132."""
    h = 1e-6
    jac = np.stack([(stride(x + h * e)[0] - stride(x - h * e)[0]) / (2 * h)
                    for e in np.eye(3)], axis=1)
    rigid = np.linalg.eigvals(jac)
    pair = rigid[np.argmax(rigid.imag)]
    assert abs(pair.imag) > 0.1  # a complex pair dominates
    return pair


def _soft_gap(pre, k_c, pair):
    """jaxwalk's multipliers on contact stiffness k_c (the fixed point of its 7-D
    step map refined from the stiff gait; the section is foot-on, not
    post-impact: multipliers do not depend on it) and the distance of their
    dominant pair from the rigid `pair`."""
    r = config_fixed_point(stiff_config(pre, k_c), iterations=4)
    m = np.array([complex(*z) for z in r["multipliers"]])
    # the flow direction and the contact's stiff, damped motion die within the
    # step: four multipliers near 0
    assert np.abs(m[3:]).max() < 1e-3
    return abs(m[np.argmax(m.imag)] - pair)


def test_floquet_multipliers_near_the_impact_maps_on_stiff_contact(rigid_gait):
    # The one stiffness of the slow test below, the suite's one independent check
    # of Floquet multipliers: k_c = 1e7, where the dominant pair lies 0.139 from
    # the rigid one (measured; -0.181 +- 0.407j against -0.200 +- 0.544j; 0.221 at
    # 1e6, 0.172 at 3e6, 0.10 at 1e8); bound 0.15, below the 0.172 of a contact
    # three times softer.
    x, _, pre = rigid_gait
    assert _soft_gap(pre, 1e7, _rigid_pair(x)) < 0.15


@pytest.mark.slow
def test_floquet_multipliers_approach_the_impact_maps(rigid_gait):
    x, _, pre = rigid_gait
    pair = _rigid_pair(x)
    gaps = [_soft_gap(pre, k_c, pair) for k_c in (1e7, 1e8)]
    # The dominant pair approaches the rigid one as the contact stiffens
    # (measured: -0.182 +- 0.401j at 1e7, -0.182 +- 0.441j at 1e8, gaps 0.14 and
    # 0.10). The approach is slow: the soft gait's period stays ~0.4 % longer
    # than the rigid one's from k_c = 1e6 to 1e8 (a contact effect that does not
    # vanish with the stiffness at this damping ratio); bound: 0.15.
    assert gaps[1] < gaps[0]
    assert gaps[1] < 0.15
