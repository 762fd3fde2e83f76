r"""The passive walker with flat feet and compliant ankles (He & Ren 2019,
Example 2).

Bodies (angles in $q$): 0 = left leg, 1 = right leg, 2 = left foot, 3 = right foot;
a lumped upper-body mass `m_a` at the hip. Six degrees of freedom (hip x, y and four
absolute angles), a state of dimension 12.

- **Legs**: hip at the origin of the leg frame, ankle at $(0, -l_l)$; centre of
  mass `c_l` below the hip (the study gives it without a reference point: we take
  it from the hip, which puts the leg's mass towards the thigh, as in a human
  leg), inertia `J_l` about the centre of mass.
- **Feet**: the foot frame has the ankle at its origin; the sole is `h_f` below
  the ankle, the heel $r_f l_f$ behind and the toe $(1 - r_f) l_f$ ahead of the
  ankle's foot point: heel $(-r_f l_f, -h_f)$, toe $((1 - r_f) l_f, -h_f)$. The
  foot's centre of mass is the centroid of the triangle ankle-heel-toe, its
  inertia `J_f` about that point. Heel and toe are point contacts.
- **Ankle angle**: $\theta_a = \pi/2 + \varphi_\mathrm{leg} - \varphi_\mathrm{foot}$,
  the angle between the leg (towards the hip) and the sole (towards the toe): 90 deg
  for an upright leg on a flat foot, smaller when the leg leans forward. The ankle
  spring-damper applies $-k_a(\theta_a - \theta_{a0}) - c_a\dot\theta_a$ to the leg
  (and the reaction to the foot) with $\theta_{a0}$ = 95 deg and
  $c_a = \sqrt{J_{fa} k_a}$, $J_{fa}$ the foot's inertia about the ankle.
- **Hip spring**: $M_h = k_h \theta_h$, $\theta_h = \varphi_L - \varphi_R$ (> 0 when
  the left leg is ahead), between the legs.

**Reduced initial state** (start of DSLF, the left heel landing): the five grid
variables `omega_right_foot`, `omega_right_leg`, `omega_left_leg`, `theta_h`
(angle between the legs) and `theta_a_right` (right ankle angle). The rest:

- the left ankle is at its equilibrium angle and the left foot turns with the left
  leg (`omega_left_foot = omega_left_leg`);
- the left heel just touches the ground (depth 0) and the right foot carries the
  whole weight normal to the slope through the elastic part of its contact forces
  (heel and toe together); these two conditions fix the right leg angle and the
  hip height (solved by Newton's method);
- the right foot's lowest contact point is at rest (no slip, no change of
  penetration), which fixes the hip velocity;
- the right foot's lowest contact point is at x = 0.

Alternatively `q` and `qd` give the full state.
"""

from __future__ import annotations

from ._base import (
    Param,
    Walker,
    contact_law,
    ground,
    hip_angle,
    nonnegative,
    positive,
    solve_root,
)

PARAMS = {
    "l_l": Param(0.8276, "m", "leg length, hip to ankle", **positive()),
    "l_f": Param(0.18, "m", "foot length, heel to toe", **positive()),
    "h_f": Param(0.05, "m", "ankle height above the sole", **positive()),
    "r_f": Param(0.25, "-", "heel fraction: heel r_f * l_f behind the ankle",
                 check=lambda v: 0 <= v <= 1, allowed="in [0, 1]"),
    "m_l": Param(13.0089, "kg", "mass of one leg", **positive()),
    "m_f": Param(1.5666, "kg", "mass of one foot", **positive()),
    "m_a": Param(46.0136, "kg", "lumped upper-body mass at the hip", **nonnegative()),
    "c_l": Param(0.2881, "m", "leg centre of mass below the hip", **nonnegative()),
    "J_l": Param(0.6473, "kg m^2", "leg inertia about its centre of mass",
                 **nonnegative()),
    "J_f": Param(0.0082, "kg m^2", "foot inertia about its centre of mass",
                 **nonnegative()),
    "k_h": Param(109.15, "N m/rad", "hip spring stiffness", **nonnegative()),
    "k_a": Param(364.73, "N m/rad", "ankle spring stiffness", **positive()),
    "theta_a0_deg": Param(95.0, "deg", "ankle equilibrium angle",
                          check=lambda v: 45 < v < 135, allowed="in (45, 135)"),
}

INITIAL = {
    "omega_right_foot": Param(-2.0, "rad/s", "angular velocity of the right foot"),
    "omega_right_leg": Param(-2.0, "rad/s", "angular velocity of the right leg"),
    "omega_left_leg": Param(-2.0, "rad/s", "angular velocity of the left leg"),
    "theta_h": Param(0.6, "rad", "angle between the legs (left ahead)",
                     check=lambda v: 0 < v < 1.5, allowed="in (0, 1.5) rad"),
    "theta_a_right_deg": Param(85.0, "deg", "right ankle angle",
                               check=lambda v: 45 < v < 135, allowed="in (45, 135)"),
    "q": Param(None, "-", "full coordinates (x, y, phi_L, phi_R, phi_fL, phi_fR); "
               "with qd, replaces the reduced state", kind=list),
    "qd": Param(None, "-", "full velocities, with q", kind=list),
}

LEFT_LEG, RIGHT_LEG, LEFT_FOOT, RIGHT_FOOT = 0, 1, 2, 3


def foot_points(p):
    """(heel, toe, centre of mass) of a foot in its frame."""
    import jax.numpy as jnp

    lf, hf, rf = p["l_f"], p["h_f"], p["r_f"]
    heel = jnp.stack([-rf * lf, -hf + 0 * lf])
    toe = jnp.stack([(1 - rf) * lf, -hf + 0 * lf])
    com = (heel + toe) / 3.0  # centroid of ankle (0, 0), heel, toe
    return heel, toe, com


def add_feet(bld, p, legs, ankle_depth):
    """Add a flat foot below each of `legs` (the lowest segment of each leg, left
    then right; the ankle `ankle_depth` below the segment's joint): the foot body,
    its heel and toe contacts and the ankle spring-damper (module doc). Returns the
    foot bodies."""
    import jax.numpy as jnp

    zero = jnp.zeros_like(jnp.asarray(ankle_depth, dtype=float))
    heel, toe, fcom = foot_points(p)
    j_fa = p["J_f"] + p["m_f"] * jnp.sum(fcom**2)
    c_a = jnp.sqrt(j_fa * p["k_a"])
    theta0 = jnp.deg2rad(p["theta_a0_deg"]) - jnp.pi / 2
    feet = []
    for side, leg in zip(("left", "right"), legs):
        foot = bld.body(f"{side}_foot", parent=leg,
                        attach=jnp.stack([zero, -ankle_depth + zero]),
                        mass=p["m_f"], com=fcom, inertia=p["J_f"])
        bld.contact(foot, pos=heel, foot=side, name=f"{side} heel")
        bld.contact(foot, pos=toe, foot=side, name=f"{side} toe")
        # ankle: theta_a - pi/2 = phi_leg - phi_foot, rest at theta_a0 - pi/2
        bld.torsion(leg, foot, k=p["k_a"], c=c_a, theta0=theta0, name=f"{side} ankle")
        feet.append(foot)
    return feet


def build(p, strategies: dict | None = None):
    """The flat-foot walker [`Model`][jaxwalk.Model] for parameter dict `p`."""
    import jax.numpy as jnp

    from .._physics._model import HIP, ModelBuilder
    from .._sim._strategies import default_strategies

    bld = ModelBuilder("flatfoot")
    ll = jnp.asarray(p["l_l"], dtype=float)
    zero = jnp.zeros_like(ll)
    legs = []
    for side in ("left", "right"):
        legs.append(bld.body(f"{side}_leg", parent=HIP, mass=p["m_l"],
                             com=jnp.stack([zero, -p["c_l"] + zero]), inertia=p["J_l"]))
    add_feet(bld, p, legs, ll)
    bld.torsion(legs[0], legs[1], k=p["k_h"], c=0.0, theta0=0.0, name="hip spring")
    bld.lumped(HIP, mass=p["m_a"])
    bld.guard(HIP)
    clearance = (strategies or {}).get("ground_clearance", True)
    return bld.build(law=contact_law(p), ground=ground(p), ref_length=ll + p["h_f"],
                     strategies=default_strategies(clearance))


def total_mass(p):
    return p["m_a"] + 2 * (p["m_l"] + p["m_f"])


def _rot(a, v):
    import jax.numpy as jnp

    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def footfall_state(p, init, leg_vector, shank_offset=0.0):
    """The reduced initial state of a two-legged flat-foot walker (module doc),
    for any leg: `leg_vector(phi)` is the vector from the hip to the ankle of a leg
    whose top segment is at angle `phi` (the leg keeps its shape and turns as one
    body), and `shank_offset` the angle of its lowest segment relative to the top
    one (the ankle angle is measured on the lowest segment).

    Returns (phi_L, phi_R, phi_fL, phi_fR, x_hip, y_hip, v_hip (2,), omega_L,
    omega_R, omega_fL, omega_fR): the top-segment and foot angles, the hip, and the
    angular velocities."""
    import jax.numpy as jnp

    heel, toe, _ = foot_points(p)
    th = jnp.asarray(init["theta_h"], dtype=float)
    ta_r = jnp.deg2rad(jnp.asarray(init["theta_a_right_deg"], dtype=float))
    ta0 = jnp.deg2rad(jnp.asarray(p["theta_a0_deg"], dtype=float))
    k_c = jnp.asarray(p["k_c"], dtype=float)
    weight = p["total_mass"] * p["g"] * jnp.cos(jnp.deg2rad(p["slope_deg"]))

    def angles(phi_r):
        phi_l = phi_r + th
        return (phi_l, phi_r, phi_l + shank_offset + jnp.pi / 2 - ta0,
                phi_r + shank_offset + jnp.pi / 2 - ta_r)

    def heights(u):
        # u = (phi_R, y_hip); hip x = 0 here (shifted at the end)
        phi_l, phi_r, phi_fl, phi_fr = angles(u[0])
        hip = jnp.stack([0.0 * u[1], u[1]])
        ankle_l = hip + leg_vector(phi_l)
        ankle_r = hip + leg_vector(phi_r)
        heel_l = ankle_l + _rot(phi_fl, heel)
        r_pts = jnp.stack([ankle_r + _rot(phi_fr, heel), ankle_r + _rot(phi_fr, toe)])
        return heel_l[1], r_pts

    def residual(u):
        heel_l_y, r_pts = heights(u)
        depth = jnp.maximum(-r_pts[:, 1], 0.0)
        force = jnp.sum(k_c * depth**1.5)
        # scaled: metres, and the weight balance in units of the weight's depth
        return jnp.stack([heel_l_y, (force / weight) - 1.0])

    dw = (weight / k_c) ** (2.0 / 3.0)
    phi0 = -th / 2
    # start with the lower right point at depth dw
    u0 = jnp.stack([phi0, -leg_vector(phi0)[1] + p["h_f"]])
    _, r0 = heights(u0)
    u0 = u0.at[1].add(-jnp.min(r0[:, 1]) - dw)

    u = solve_root(lambda u, _: residual(u), u0)
    phi_l, phi_r, phi_fl, phi_fr = angles(u[0])
    _, r_pts = heights(u)
    low = jnp.argmin(r_pts[:, 1])
    contact = r_pts[low]
    x_hip = -contact[0]
    w_fr = jnp.asarray(init["omega_right_foot"], dtype=float)
    w_r = jnp.asarray(init["omega_right_leg"], dtype=float)
    w_l = jnp.asarray(init["omega_left_leg"], dtype=float)
    # the right foot's lowest point at rest: v_hip + w_R x (ankle - hip)
    # + w_fR x (point - ankle) = 0
    a = leg_vector(phi_r)
    b = contact - (jnp.stack([0.0, u[1]]) + a)

    def cross(w, r):
        return jnp.stack([-w * r[1], w * r[0]])

    v_hip = -(cross(w_r, a) + cross(w_fr, b))
    return phi_l, phi_r, phi_fl, phi_fr, x_hip, u[1], v_hip, w_l, w_r, w_l, w_fr


def initial_state(p, init):
    """Full state y0 = (q, qd) from the reduced initial state (module doc)."""
    import jax.numpy as jnp

    ll = jnp.asarray(p["l_l"], dtype=float)
    p = {**p, "total_mass": total_mass(p)}
    phi_l, phi_r, phi_fl, phi_fr, x, y, v, w_l, w_r, w_fl, w_fr = footfall_state(
        p, init, lambda phi: _rot(phi, jnp.stack([0.0 * ll, -ll])))
    q = jnp.stack([x, y, phi_l, phi_r, phi_fl, phi_fr])
    qd = jnp.stack([v[0], v[1], w_l, w_r, w_fl, w_fr])
    return jnp.concatenate([q, qd])


def angles(q):
    """Hip angle (left leg minus right) and ankle angles theta_a (module doc)."""
    import jax.numpy as jnp

    return {
        **hip_angle(q),
        "left ankle": jnp.pi / 2 + q[:, 2] - q[:, 4],
        "right ankle": jnp.pi / 2 + q[:, 3] - q[:, 5],
    }


FLATFOOT = Walker(
    name="flatfoot",
    doc=__doc__,
    params=PARAMS,
    initial=INITIAL,
    build=build,
    initial_state=initial_state,
    n_q=6,
    headline=("k_h", "k_a"),
    angles=angles,
)
