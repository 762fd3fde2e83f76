r"""The round-foot compass walker (He & Ren 2019, Example 1).

Two identical rigid legs on a hip joint, a lumped mass at the hip, and a circular
foot arc of radius `rho` at the end of each leg; passive, down a slope.

Bodies (angles in $q$): 0 = left leg, 1 = right leg. Each leg's frame has the hip at
its origin and the foot's lowest point at local $(0, -l)$ when $\varphi = 0$; the
centre of the foot arc is at $(0, -(l - \rho))$ and the leg's centre of mass at
$(0, -b)$. Leg inertia about its centre of mass is $m r_g^2$. With `rho = 0` the
feet are points (the classic compass gait walker).

**Reduced initial state** (start of DSLF, the left foot landing): `theta_h` (angle
between the legs, left ahead), `omega_right_leg`, `omega_left_leg` (rad/s). The right
(trailing) foot carries the body weight: its penetration is set so that the elastic
normal force equals the weight component normal to the slope,
$\delta_w = (W\cos\gamma / k_c)^{2/3}$. The left foot just touches (penetration 0).
The leg angles follow from these two heights and `theta_h`. The right foot rolls
without slipping and without a change of penetration, so the hip velocity is that of
the right leg rotating about its contact point. The right foot's contact point is
at x = 0. Alternatively `q` and `qd` give the full state.
"""

from __future__ import annotations

from ._base import (
    Param,
    Walker,
    contact_law,
    ground,
    nonnegative,
    positive,
    solve_root,
)

# Table III of the study: (b, r_g) of the six mass distributions.
CASES = {
    1: (0.1356, 0.1192),
    2: (0.1547, 0.1112),
    3: (0.1739, 0.1077),
    4: (0.1930, 0.1067),
    5: (0.2122, 0.1091),
    6: (0.2313, 0.1146),
}

PARAMS = {
    "l": Param(0.4143, "m", "leg length, hip to the foot's lowest point", **positive()),
    "rho": Param(0.0860, "m", "foot radius (0 = point feet; < l)", **nonnegative()),
    "m": Param(5.1587, "kg", "mass of one leg", **positive()),
    "M": Param(1.2826, "kg", "lumped hip mass", **nonnegative()),
    "b": Param(0.1930, "m", "leg centre of mass below the hip", **nonnegative()),
    "r_g": Param(0.1067, "m", "leg radius of gyration about its centre of mass",
                 **nonnegative()),
    "case": Param(0, "-", "Table III case 1-6 sets b and r_g (0 = use b, r_g)",
                  check=lambda v: v in range(7), allowed="an integer 0..6", kind=int),
}

INITIAL = {
    "theta_h": Param(0.45, "rad", "angle between the legs (left leg ahead)",
                     check=lambda v: 0 < v < 3.0, allowed="in (0, 3) rad"),
    "omega_right_leg": Param(-1.0, "rad/s", "angular velocity of the right (trailing) leg"),
    "omega_left_leg": Param(-1.0, "rad/s", "angular velocity of the left (landing) leg"),
    "q": Param(None, "-", "full coordinates (x, y, phi_left, phi_right); with qd, "
               "replaces the reduced state", kind=list),
    "qd": Param(None, "-", "full velocities, with q", kind=list),
}


def params_with_case(p):
    case = int(p.get("case", 0))
    if case:
        p = dict(p)
        p["b"], p["r_g"] = CASES[case]
    return p


def build(p, strategies: dict | None = None):
    """The compass-walker [`Model`][jaxwalk.Model] for parameter dict `p`."""
    import jax.numpy as jnp

    from .._physics._model import HIP, ModelBuilder
    from .._sim._strategies import default_strategies

    bld = ModelBuilder("compass")
    l, rho, m, b, rg = p["l"], p["rho"], p["m"], p["b"], p["r_g"]
    zero = jnp.zeros_like(jnp.asarray(l, dtype=float))
    for side in ("left", "right"):
        leg = bld.body(
            f"{side}_leg", parent=HIP, mass=m, com=jnp.stack([zero, -b + zero]),
            inertia=m * rg**2,
        )
        bld.contact(leg, pos=jnp.stack([zero, -(l - rho)]), radius=rho, foot=side,
                    name=f"{side} foot")
    bld.lumped(HIP, mass=p["M"])
    return bld.build(
        law=contact_law(p), ground=ground(p), ref_length=l,
        strategies=default_strategies((strategies or {}).get("ground_clearance", True)),
    )


def weight_depth(p):
    """Penetration at which the elastic normal force carries the weight."""
    import jax.numpy as jnp

    w = (p["M"] + 2 * p["m"]) * p["g"] * jnp.cos(jnp.deg2rad(p["slope_deg"]))
    return (w / p["k_c"]) ** (2.0 / 3.0)


def initial_state(p, init):
    """Full state y0 = (x, y, phi_L, phi_R, xd, yd, omega_L, omega_R)."""
    import jax.numpy as jnp

    l, rho = p["l"], p["rho"]
    r = l - rho
    th = jnp.asarray(init["theta_h"], dtype=float)
    dw = weight_depth(p)

    # (l - rho)(cos phi_R - cos(phi_R + theta)) = delta_w, phi_R near -theta/2.
    def f(phi, _):
        return r * (jnp.cos(phi) - jnp.cos(phi + th)) - dw

    phi_r = solve_root(f, -th / 2)
    phi_l = phi_r + th
    x = -r * jnp.sin(phi_r)
    y = rho - dw + r * jnp.cos(phi_r)
    w_r = jnp.asarray(init["omega_right_leg"], dtype=float)
    w_l = jnp.asarray(init["omega_left_leg"], dtype=float)
    # Contact point of the right foot relative to the hip; it has zero velocity.
    px, py = r * jnp.sin(phi_r), -r * jnp.cos(phi_r) - rho
    vx, vy = w_r * py, -w_r * px
    return jnp.stack([x, y, phi_l, phi_r, vx, vy, w_l, w_r])


def cross_checks(p):
    out = []
    if p["rho"] >= p["l"]:
        out.append(("params.rho", p["rho"], f"must be < params.l = {p['l']}"))
    if p["b"] > p["l"]:
        out.append(("params.b", p["b"], f"must be <= params.l = {p['l']}"))
    return out


COMPASS = Walker(
    name="compass",
    doc=__doc__,
    params=PARAMS,
    initial=INITIAL,
    build=build,
    initial_state=initial_state,
    cross_checks=cross_checks,
    n_q=4,
    prepare=params_with_case,
    headline=("b", "r_g"),
)

