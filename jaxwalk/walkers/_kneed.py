r"""The level walker with knees, compliant ankles and actuation (He & Ren 2019,
Example 3).

Bodies (angles in $q$): 0 = left thigh, 1 = right thigh, 2 = left shank, 3 = right
shank, 4 = left foot, 5 = right foot; a lumped upper-body mass `m_a` at the hip.
Eight degrees of freedom (hip x, y and six absolute angles), a state of dimension
16. Feet, ankles, contact and the lumped mass are those of the flat-foot walker
(`jaxwalk.walkers._flatfoot`); there is no hip spring.

- **Thigh**: hip at its origin, knee at $(0, -l_t)$, centre of mass `c_t` below
  the hip, inertia `J_t` about it. **Shank**: knee at its origin, ankle at
  $(0, -l_s)$, centre of mass `c_s` below the knee, inertia `J_s`. With the
  study's values the two segments of a straight leg have the length, mass,
  centre of mass and inertia of the flat-foot walker's leg.
- **Knee angle** $\theta_k = \varphi_\mathrm{thigh} - \varphi_\mathrm{shank}$,
  flexion positive (the shank swings behind the thigh).
- **Knee stop**: a point-plane contact between shank and thigh. The point is on
  the shank's axis `r_stop` below the knee; the plane contains the thigh's axis
  and the knee. Straight or flexed, the point is behind the plane; past straight
  (hyperextension, $\theta_k < 0$) it penetrates by $r_\mathrm{stop}
  \sin(-\theta_k)$ and a Hunt-Crossley force with the stop's own stiffness
  `k_stop` and damping `c_stop` pushes it back (no friction: the pads do not slide
  much). The study gives no values for the stop: ours make it stiff enough to hold
  the full locking torque with about 0.03 deg of hyperextension, with the same
  damping-to-stiffness ratio as the foot contact.
- **Knee lock**: $M_k = c_{k1} e^{-c_{k2}\theta_k}$, extending the knee (an
  actuator with law `exp_lock` on the thigh-shank pair), switched by
  [`KneeLock`][jaxwalk._sim._actuation.KneeLock] (it frees at that leg's foot-off;
  with `strategies.knee_unlock = "heel_strike"` at the other heel strike; with
  `"impact_end"` at its foot-off but not before the other heel strike has
  stopped compressing the landing foot; with `"quiet"` at its foot-off or
  after it, once the knee's rate is below `params.knee_quiet_rate`), its torque
  falling to zero at once or,
  with `params.knee_release_time` > 0, along a smooth ramp over that time. It
  is strongest at the straight knee
  and fades as the knee flexes; past straight it grows, which the stop must hold:
  the config check asks that an equilibrium of lock and stop exists.
- **Ankle**: spring-damper as the flat-foot walker (equilibrium `theta_a0_deg`,
  $c_a = \sqrt{J_{fa} k_a}$), on the shank-foot pair; plus the push-off torque
  `tau_a` (plantarflexing: it turns the shank forward and the toe down), switched
  by [`AnkleActuation`][jaxwalk._sim._actuation.AnkleActuation].
- **Hip**: per leg a torque $M_h = \max(-k_h(\theta - \theta_{h0}), 0)$ on the
  swing thigh, the reaction on the stance thigh; switched by
  [`HipActuation`][jaxwalk._sim._actuation.HipActuation]. The study (its eq. 12) reads
  $\theta$ as "the relative angle between swing leg to supporting leg": with
  `strategies.hip_angle = "legs"` (the default) it is the angle between the two
  leg lines, hip to ankle, which trails the swing thigh while its knee is bent;
  with `"thighs"` it is the swing thigh's angle minus the stance thigh's.
  `params.hip_blend` h (with `"legs"`) reads between the two, legs + (1 - h)
  (thighs - legs): 1 (the default) the leg lines, 0 the thighs, a homotopy in
  between.
- **Guards**: the hip and both knees (a knee touching the ground is a fall).
- No ground-clearance switch: the knee gives the clearance.

**Reduced initial state** (start of DSLF, left heel landing): the five numbers of
the flat-foot walker, built the same way, with both legs straight and locked. A
locked straight knee rests where the lock and the stop balance (a small
hyperextension $\psi_e$, solved by Newton's method), so the legs start at that
shape: `theta_h` is the angle between the thighs and every segment of a leg turns
with that leg's angular velocity.
"""

from __future__ import annotations

import numpy as np

from ._base import (
    Param,
    Walker,
    contact_law,
    ground,
    hip_angle,
    nonnegative,
    positive,
    solve_root,
    strategy_choice,
)
from ._flatfoot import INITIAL as FLAT_INITIAL
from ._flatfoot import PARAMS as FLAT
from ._flatfoot import _rot, add_feet, footfall_state

PARAMS = {
    "l_t": Param(0.3976, "m", "thigh length, hip to knee", **positive()),
    "m_t": Param(9.3014, "kg", "mass of one thigh", **positive()),
    "J_t": Param(0.1412, "kg m^2", "thigh inertia about its centre of mass",
                 **nonnegative()),
    "c_t": Param(0.17, "m", "thigh centre of mass below the hip", **nonnegative()),
    "l_s": Param(0.43, "m", "shank length, knee to ankle", **positive()),
    "m_s": Param(3.7075, "kg", "mass of one shank", **positive()),
    "J_s": Param(0.0511, "kg m^2", "shank inertia about its centre of mass",
                 **nonnegative()),
    "c_s": Param(0.1867, "m", "shank centre of mass below the knee", **nonnegative()),
    **{k: FLAT[k] for k in ("l_f", "h_f", "r_f", "m_f", "m_a", "J_f", "theta_a0_deg")},
    "k_a": Param(360.0, "N m/rad", "ankle spring stiffness", **positive()),
    "tau_a": Param(30.0, "N m", "ankle push-off torque while on", **nonnegative()),
    "k_h": Param(25.0, "N m/rad", "hip actuation stiffness", **nonnegative()),
    "theta_h0": Param(0.16, "rad", "hip actuation target: swing leg this far ahead "
                      "(strategies.hip_angle)",
                      check=lambda v: -1.0 < v < 1.5, allowed="in (-1, 1.5) rad"),
    "hip_blend": Param(1.0, "-", "with strategies.hip_angle = legs, the weight of the "
                       "leg lines in the hip law's angle, legs + (1 - w) (thighs - "
                       "legs): 1 the leg lines, 0 the thighs (a homotopy between them)",
                       check=lambda v: -0.5 <= v <= 1.5, allowed="in [-0.5, 1.5]"),
    "c_k1": Param(1000.0, "N m", "knee lock torque at the straight knee",
                  **nonnegative()),
    "c_k2": Param(100.0, "1/rad", "knee lock decay with flexion", **positive()),
    "knee_release_time": Param(0.0, "s", "a released knee lock's torque falls to "
                               "zero along a smooth ramp over this time (0: at once)",
                               **nonnegative()),
    "knee_quiet_rate": Param(1.0, "rad/s", "with strategies.knee_unlock = quiet, a "
                             "knee frees at or after its foot-off once its rate "
                             "(shank against thigh) is below this", **positive()),
    "r_stop": Param(0.05, "m", "knee stop point below the knee on the shank",
                    **positive()),
    "k_stop": Param(2e11, "N m^-1.5", "knee stop Hunt-Crossley stiffness",
                    **positive()),
    "c_stop": Param(1e12, "N s m^-2.5", "knee stop Hunt-Crossley damping",
                    **nonnegative()),
}

INITIAL = {
    **{k: v for k, v in FLAT_INITIAL.items() if k not in ("q", "qd")},
    "theta_h": Param(0.6, "rad", "angle between the thighs (left ahead)",
                     check=lambda v: 0 < v < 1.5, allowed="in (0, 1.5) rad"),
    "q": Param(None, "-", "full coordinates (x, y, phi_tL, phi_tR, phi_sL, phi_sR, "
               "phi_fL, phi_fR); with qd, replaces the reduced state", kind=list),
    "qd": Param(None, "-", "full velocities, with q", kind=list),
}

SIDES = ("left", "right")


def lock_balance(p, psi, lock=None, xp=None):
    r"""$\log$ of the knee lock's torque minus $\log$ of the stop's at the
    hyperextension `psi` (rad): $\log c_{k1} + c_{k2}\psi - \log(k_s (r
    \sin\psi)^{1.5} r\cos\psi)$; zero where they balance. `lock` replaces c_k1;
    `xp` is the array module (default `jax.numpy`; numpy for the config's check,
    which runs before JAX is set up)."""
    if xp is None:
        import jax.numpy as xp

    lock = p["c_k1"] if lock is None else lock
    return (xp.log(lock) + p["c_k2"] * psi - xp.log(p["k_stop"])
            - 2.5 * xp.log(p["r_stop"]) - 1.5 * xp.log(xp.sin(psi))
            - xp.log(xp.cos(psi)))


def lock_equilibrium(p):
    r"""The hyperextension $\psi_e$ (rad) at which the knee lock and the stop
    balance ([`lock_balance`][] = 0), the smaller root: Newton's method
    ([`solve_root`][jaxwalk.solve_root]) from the stop's compression under the
    lock's torque alone $\psi_0$, the iterates kept between $0.1\psi_0$ and
    $1.5 / c_{k2}$ (the balance's minimum lies near $1.5 / c_{k2}$ for small
    $\psi$, the larger root beyond it); where the two do not balance (no root),
    the last iterate. 0 when the lock torque is 0."""
    import jax.numpy as jnp

    t = jnp.asarray(p["c_k1"], dtype=float)
    c2 = jnp.asarray(p["c_k2"], dtype=float)
    k = jnp.asarray(p["k_stop"], dtype=float)
    r = jnp.asarray(p["r_stop"], dtype=float)
    on = t > 0
    t_safe = jnp.where(on, t, 1.0)
    psi0 = jnp.minimum((t_safe / (k * r**2.5)) ** (2.0 / 3.0), 0.5 / c2)
    psi = solve_root(lambda psi, _: lock_balance(p, psi, t_safe), psi0, tol=1e-12,
                     max_steps=30, lower=0.1 * psi0, upper=1.5 / c2)
    return jnp.where(on, psi, 0.0)


def build(p, strategies: dict | None = None):
    """The kneed walker [`Model`][jaxwalk.Model] for parameter dict `p`."""
    import jax.numpy as jnp

    from .._physics._model import HIP, ModelBuilder
    from .._sim._actuation import AnkleActuation, HipActuation, KneeLock
    from .._sim._strategies import (
        FailureDetection,
        GroundClearance,
        Periodicity,
        PhaseBookkeeping,
    )

    choice = strategy_choice(KNEED_STRATEGIES, strategies)
    bld = ModelBuilder("kneed")
    lt = jnp.asarray(p["l_t"], dtype=float)
    zero = jnp.zeros_like(lt)
    thighs = [bld.body(f"{s}_thigh", parent=HIP, mass=p["m_t"],
                       com=jnp.stack([zero, -p["c_t"] + zero]), inertia=p["J_t"])
              for s in SIDES]
    shanks = [bld.body(f"{s}_shank", parent=t, attach=jnp.stack([zero, -lt]),
                       mass=p["m_s"], com=jnp.stack([zero, -p["c_s"] + zero]),
                       inertia=p["J_s"]) for s, t in zip(SIDES, thighs)]
    feet = add_feet(bld, p, shanks, jnp.asarray(p["l_s"], dtype=float))
    for s, t, sh in zip(SIDES, thighs, shanks):
        bld.stop(t, sh, pos=jnp.stack([zero, -p["r_stop"] + zero]), normal=(1.0, 0.0),
                 k=p["k_stop"], c=p["c_stop"], name=f"{s} knee stop")
    locks = [bld.actuator(t, sh, torque=p["c_k1"], rate=p["c_k2"], law="exp_lock",
                          powered=False, release_time=p["knee_release_time"],
                          quiet_rate=p["knee_quiet_rate"], name=f"{s} knee lock")
             for s, t, sh in zip(SIDES, thighs, shanks)]
    # ankle_actuation and hip_actuation scale their torques (values, traced: a
    # toggle compiles no new program); their strategies are always there
    ankle_on = 1.0 if choice["ankle_actuation"] else 0.0
    hip_on = 1.0 if choice["hip_actuation"] else 0.0
    ankles = [bld.actuator(sh, f, torque=p["tau_a"] * ankle_on, law="constant",
                           name=f"{s} ankle push-off")
              for s, sh, f in zip(SIDES, shanks, feet)]
    legs = choice["hip_angle"] == "legs"
    hips = [bld.actuator(thighs[i], thighs[1 - i], rate=p["k_h"] * hip_on,
                         theta0=p["theta_h0"],
                         law="push_spring", name=f"{SIDES[i]} hip",
                         lines=(feet[i], feet[1 - i]) if legs else None,
                         line_weight=p["hip_blend"])
            for i in range(2)]
    bld.lumped(HIP, mass=p["m_a"])
    bld.guard(HIP)
    for side, sh in zip(SIDES, shanks):
        bld.guard(sh, name=f"{side} knee")  # the shank's origin
    strategies = (GroundClearance(),) if choice["ground_clearance"] else ()
    strategies += (PhaseBookkeeping(), KneeLock(stops=(0, 1), locks=tuple(locks),
                                                mode=choice["knee_lock"],
                                                unlock=choice["knee_unlock"]))
    strategies += (AnkleActuation(ankles=tuple(ankles), springs=(0, 1)),
                   HipActuation(hips=tuple(hips), locks=tuple(locks)))
    strategies += (FailureDetection(), Periodicity())
    return bld.build(law=contact_law(p), ground=ground(p),
                     ref_length=lt + p["l_s"] + p["h_f"], strategies=strategies)


def total_mass(p):
    return p["m_a"] + 2 * (p["m_t"] + p["m_s"] + p["m_f"])


def initial_state(p, init):
    """Full state y0 = (q, qd) from the reduced initial state (module doc)."""
    import jax.numpy as jnp

    lt = jnp.asarray(p["l_t"], dtype=float)
    ls = jnp.asarray(p["l_s"], dtype=float)
    psi = lock_equilibrium(p)

    def leg(phi):
        thigh = _rot(phi, jnp.stack([0.0 * lt, -lt]))
        return thigh + _rot(phi + psi, jnp.stack([0.0 * ls, -ls]))

    p = {**p, "total_mass": total_mass(p)}
    phi_l, phi_r, phi_fl, phi_fr, x, y, v, w_l, w_r, w_fl, w_fr = footfall_state(
        p, init, leg, shank_offset=psi)
    q = jnp.stack([x, y, phi_l, phi_r, phi_l + psi, phi_r + psi, phi_fl, phi_fr])
    qd = jnp.stack([v[0], v[1], w_l, w_r, w_l, w_r, w_fl, w_fr])
    return jnp.concatenate([q, qd])


def angles(q):
    """Hip angle (left thigh minus right), knee angles theta_k (flexion positive)
    and ankle angles theta_a."""
    import jax.numpy as jnp

    return {
        **hip_angle(q),
        "left knee": q[:, 2] - q[:, 4],
        "right knee": q[:, 3] - q[:, 5],
        "left ankle": jnp.pi / 2 + q[:, 4] - q[:, 6],
        "right ankle": jnp.pi / 2 + q[:, 5] - q[:, 7],
    }


def cross_checks(p):
    out = []
    if p["c_k1"] > 0:
        # lock and stop must balance somewhere: min over psi of
        # log(lock) - log(stop torque) below zero
        psi = np.linspace(1e-7, min(0.5, 3.0 / p["c_k2"]), 20001)
        if np.min(lock_balance(p, psi, xp=np)) >= 0:
            out.append(("params.k_stop", p["k_stop"],
                        f"too soft to hold the knee lock (c_k1 = {p['c_k1']}, c_k2 = "
                        f"{p['c_k2']}): the stop never balances it; raise k_stop or "
                        "r_stop, or lower c_k1"))
    return out


KNEED_STRATEGIES = {"ground_clearance": False, "knee_lock": "events",
                    "knee_unlock": "foot_off",
                    "ankle_actuation": True, "hip_actuation": True, "hip_angle": "legs"}

KNEED = Walker(
    name="kneed",
    doc=__doc__,
    params=PARAMS,
    initial=INITIAL,
    build=build,
    initial_state=initial_state,
    cross_checks=cross_checks,
    n_q=8,
    headline=("tau_a", "k_h", "theta_h0"),
    angles=angles,
    strategies=KNEED_STRATEGIES,
)
