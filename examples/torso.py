r"""A compass walker with a torso: a walker jaxwalk does not ship, written with
jaxwalk's public names only (the "Your own walker" page of the docs walks
through it).

Two rigid legs on a hip joint with round feet, as the study's compass walker
(Example 1), and a torso on the same hip joint: its centre of mass `c_t` above the
hip, held up by a torsional spring-damper to each leg (stiffness `k_t`, damping
`c_t_damp`), so that it rides near the bisector of the legs. Passive, down a slope.

Bodies (angles in $q$): 0 = left leg, 1 = right leg, 2 = torso; q = (x, y,
phi_left, phi_right, phi_torso), the hip's position and each body's angle from
the vertical (positive anticlockwise, walking towards +x down the slope).

Reduced initial state (at a footfall of the left foot): `theta_h` (angle between
the legs, left ahead), `omega_right_leg`, `omega_left_leg` (rad/s); the torso
starts on the legs' bisector, turning at their mean rate. The trailing (right)
foot carries the walker's weight, the landing (left) foot just touches; the right
foot rolls without slipping.
"""

import jax.numpy as jnp

from jaxwalk import (
    HIP,
    ModelBuilder,
    Param,
    Walker,
    contact_law,
    default_strategies,
    ground,
    nonnegative,
    positive,
    solve_root,
)

PARAMS = {
    "l": Param(0.4143, "m", "leg length, hip to the foot's lowest point", **positive()),
    "rho": Param(0.0860, "m", "foot radius", **nonnegative()),
    "m": Param(5.1587, "kg", "mass of one leg", **positive()),
    "M": Param(1.2826, "kg", "lumped hip mass", **nonnegative()),
    "b": Param(0.1930, "m", "leg centre of mass below the hip", **nonnegative()),
    "r_g": Param(0.1067, "m", "leg radius of gyration about its centre of mass",
                 **nonnegative()),
    "m_t": Param(1.0, "kg", "torso mass", **positive()),
    "c_t": Param(0.1, "m", "torso centre of mass above the hip", **nonnegative()),
    "r_t": Param(0.05, "m", "torso radius of gyration about its centre of mass",
                 **nonnegative()),
    "k_t": Param(10.0, "N m/rad", "stiffness of each torso-leg spring", **positive()),
    "c_t_damp": Param(0.05, "N m s/rad", "damping of each torso-leg spring",
                      **nonnegative()),
}

INITIAL = {
    "theta_h": Param(0.5, "rad", "angle between the legs (left leg ahead)",
                     check=lambda v: 0 < v < 3.0, allowed="in (0, 3) rad"),
    "omega_right_leg": Param(-2.3, "rad/s", "angular velocity of the right (trailing) leg"),
    "omega_left_leg": Param(-2.0, "rad/s", "angular velocity of the left (landing) leg"),
}


def build(p, strategies):
    """The model for the parameter dict `p` (every model section flattened)."""
    l, rho, m, b, rg = p["l"], p["rho"], p["m"], p["b"], p["r_g"]
    zero = jnp.zeros_like(jnp.asarray(l, dtype=float))
    bld = ModelBuilder("torso")
    legs = []
    for side in ("left", "right"):
        leg = bld.body(f"{side}_leg", parent=HIP, mass=m, com=jnp.stack([zero, -b]),
                       inertia=m * rg**2)
        bld.contact(leg, pos=jnp.stack([zero, -(l - rho)]), radius=rho, foot=side,
                    name=f"{side} foot")
        legs.append(leg)
    torso = bld.body("torso", parent=HIP, mass=p["m_t"],
                     com=jnp.stack([zero, zero + p["c_t"]]),
                     inertia=p["m_t"] * p["r_t"] ** 2)
    for side, leg in zip(("left", "right"), legs):
        bld.torsion(torso, leg, k=p["k_t"], c=p["c_t_damp"], name=f"{side} torso spring")
    bld.lumped(HIP, mass=p["M"])
    bld.guard(HIP)
    return bld.build(law=contact_law(p), ground=ground(p), ref_length=l,
                     strategies=default_strategies(strategies["ground_clearance"]))


def initial_state(p, init):
    """The full state (q, qd), shape (10,), from the reduced one (module doc)."""
    l, rho = p["l"], p["rho"]
    r = l - rho
    th = jnp.asarray(init["theta_h"], dtype=float)
    weight = (p["M"] + 2 * p["m"] + p["m_t"]) * p["g"] * jnp.cos(jnp.deg2rad(p["slope_deg"]))
    depth = (weight / p["k_c"]) ** (2.0 / 3.0)  # the trailing foot carries the weight

    # the two feet's heights differ by the weight-bearing depth: phi_R near -theta/2
    phi_r = solve_root(lambda phi, _: r * (jnp.cos(phi) - jnp.cos(phi + th)) - depth,
                       -th / 2)
    phi_l = phi_r + th
    w_r = jnp.asarray(init["omega_right_leg"], dtype=float)
    w_l = jnp.asarray(init["omega_left_leg"], dtype=float)
    x = -r * jnp.sin(phi_r)
    y = rho - depth + r * jnp.cos(phi_r)
    # the right foot's contact point, relative to the hip, does not move
    px, py = r * jnp.sin(phi_r), -r * jnp.cos(phi_r) - rho
    q = jnp.stack([x, y, phi_l, phi_r, (phi_l + phi_r) / 2])
    qd = jnp.stack([w_r * py, -w_r * px, w_l, w_r, (w_l + w_r) / 2])
    return jnp.concatenate([q, qd])


def cross_checks(p):
    if p["rho"] >= p["l"]:
        return [("params.rho", p["rho"], f"must be < params.l = {p['l']}")]
    return []


def angles(q):
    """The time-history picture's angles from q (T, 5)."""
    return {"hip angle": q[:, 2] - q[:, 3], "torso pitch": q[:, 4]}


TORSO = Walker(
    name="torso",
    doc=__doc__,
    params=PARAMS,
    initial=INITIAL,
    build=build,
    initial_state=initial_state,
    n_q=5,
    cross_checks=cross_checks,
    headline=("m_t", "k_t"),
    angles=angles,
)
