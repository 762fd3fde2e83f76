r"""Equations of motion of a [`Model`][], as pure functions.

With the positions $p_k(q)$ of all mass points (body centres of mass and lumped
masses), the kinetic energy is
$T = \tfrac12 \sum_k m_k |J_k \dot q|^2 + \tfrac12 \sum_b I_b \dot\varphi_b^2$,
$J_k = \partial p_k / \partial q$. Lagrange's equations then read

$$M(q)\,\ddot q = \sum_k m_k J_k^\top (g - a_k^0) + Q_\mathrm{joint} +
Q_\mathrm{contact} + Q_\mathrm{act},\qquad M = \sum_k m_k J_k^\top J_k +
\mathrm{diag}(0, 0, I_b),$$

where $a_k^0 = \dot J_k \dot q$ is the velocity-product part of the acceleration of
point $k$. $J_k$ and $a_k^0$ come from JAX forward-mode autodiff of the kinematics,
so any walker made with the builder gets exact equations with no hand derivation.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._contact import contact_elastic_energy, friction_coefficient, normal_force
from ._linalg import cholesky_solve
from ._model import HIP, Model


class Gates(eqx.Module):
    """What the strategies switch, as read by the force laws.

    - `contact (n_feet,)`: 1 where a foot's contacts are on, 0 where off.
    - `actuator (n_actuators,)`: gate of each actuator torque, in [-1, 1].
    """

    contact: Float[Array, " nf"]
    actuator: Float[Array, " na"]


class ContactInfo(eqx.Module):
    """Per-contact quantities at one state (each of shape `(n_contacts,)`).

    - `depth`: penetration delta (m), positive when below the ground.
    - `depth_rate`: d(delta)/dt (m/s).
    - `slip`: tangential velocity of the material contact point (m/s).
    - `normal`, `friction`: normal and tangential force on the foot (N).
    - `x`: slope coordinate of the contact point (m).
    """

    depth: Array
    depth_rate: Array
    slip: Array
    normal: Array
    friction: Array
    x: Array


def _rotate(phi, p):
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], -1)


def _idx(bodies, n_bodies):
    # HIP (-1) maps to the extra last slot of the extended arrays.
    return np.array([n_bodies if b == HIP else b for b in bodies], dtype=np.int32)


def joint_positions(model: Model, q):
    """World position (nb, 2) of every body's joint."""
    st = model.structure
    hip, phi = q[:2], q[2:]
    out = []
    for i, parent in enumerate(st.parents):
        if parent == HIP:
            out.append(hip + model.attach[i])
        else:
            out.append(out[parent] + _rotate(phi[parent], model.attach[i]))
    return jnp.stack(out)


def world_points(model: Model, q, bodies, local):
    """World positions (k, 2) of points given in the frames of `bodies`."""
    if len(bodies) == 0:
        return jnp.zeros((0, 2))
    nb = model.structure.n_bodies
    origin = jnp.concatenate([joint_positions(model, q), q[None, :2]], 0)
    phi = jnp.concatenate([q[2:], jnp.zeros(1)])
    idx = _idx(bodies, nb)
    return origin[idx] + _rotate(phi[idx], local)


def _mass_points(model: Model, q):
    st = model.structure
    bodies = tuple(range(st.n_bodies)) + st.lumped_bodies
    local = jnp.concatenate([model.com, model.lumped_pos], 0)
    return world_points(model, q, bodies, local)


def point_masses(model: Model):
    return jnp.concatenate([model.mass, model.lumped_mass])


def contact_centres(model: Model, q):
    return world_points(model, q, model.structure.contact_bodies, model.contact_pos)


def guard_points(model: Model, q):
    return world_points(model, q, model.structure.guard_bodies, model.guard_pos)


def body_angle_rates(model: Model, qd, bodies):
    nb = model.structure.n_bodies
    ext = jnp.concatenate([qd[2:], jnp.zeros(1)])
    return ext[_idx(bodies, nb)]


def mass_matrix(model: Model, q):
    """M(q), shape (n_q, n_q)."""
    jac = jax.jacfwd(lambda q_: _mass_points(model, q_))(q)
    m = point_masses(model)
    mm = jnp.einsum("k,kin,kim->nm", m, jac, jac)
    return mm + jnp.diag(jnp.concatenate([jnp.zeros(2), model.inertia]))


def contact_state(model: Model, q, qd, gates: Gates):
    """Contact kinematics and forces: ([`ContactInfo`][], centre Jacobian)."""
    st = model.structure
    law, ground = model.law, model.ground
    fn = lambda q_: contact_centres(model, q_)  # noqa: E731
    centre, vel = jax.jvp(fn, (q,), (qd,))
    jac = jax.jacfwd(fn)(q)
    r = model.contact_radius
    omega = body_angle_rates(model, qd, st.contact_bodies)
    depth = r - (centre[:, 1] - ground.height(centre[:, 0]))
    depth_rate = -vel[:, 1]
    slip = vel[:, 0] + omega * r
    gate = gates.contact[np.array(st.contact_feet, dtype=np.int32)]
    fn_ = normal_force(depth, depth_rate, law) * gate
    ft = -friction_coefficient(slip, law) * fn_
    info = ContactInfo(
        depth=depth, depth_rate=depth_rate, slip=slip, normal=fn_, friction=ft,
        x=centre[:, 0],
    )
    return info, jac


def _torsion(model: Model, q, qd):
    st = model.structure
    if not st.torsion_pairs:
        return jnp.zeros(0), jnp.zeros(0)
    a = _idx([p[0] for p in st.torsion_pairs], st.n_bodies)
    b = _idx([p[1] for p in st.torsion_pairs], st.n_bodies)
    phi = jnp.concatenate([q[2:], jnp.zeros(1)])
    om = jnp.concatenate([qd[2:], jnp.zeros(1)])
    theta = phi[a] - phi[b]
    theta_dot = om[a] - om[b]
    return theta, theta_dot


def _apply_pair_torques(model: Model, pairs, tau):
    """Generalised force of torques `tau` on bodies a and reactions on b."""
    nb = model.structure.n_bodies
    out = jnp.zeros(nb + 1)
    if pairs:
        a = _idx([p[0] for p in pairs], nb)
        b = _idx([p[1] for p in pairs], nb)
        out = out.at[a].add(tau).at[b].add(-tau)
    return jnp.concatenate([jnp.zeros(2), out[:nb]])


def accelerations(model: Model, q, qd, gates: Gates):
    """qdd and the contact info at (q, qd) under `gates`."""
    st = model.structure
    pts = lambda q_: _mass_points(model, q_)  # noqa: E731
    jac = jax.jacfwd(pts)(q)
    vel_fn = lambda q_: jax.jvp(pts, (q_,), (qd,))[1]  # noqa: E731
    a0 = jax.jvp(vel_fn, (q,), (qd,))[1]
    m = point_masses(model)
    g = model.ground.gravity_vector()
    mm = jnp.einsum("k,kin,kim->nm", m, jac, jac) + jnp.diag(
        jnp.concatenate([jnp.zeros(2), model.inertia])
    )
    force = jnp.einsum("k,kin,ki->n", m, jac, g[None, :] - a0)

    theta, theta_dot = _torsion(model, q, qd)
    tau_t = -model.torsion_k * (theta - model.torsion_theta0) - model.torsion_c * theta_dot
    force = force + _apply_pair_torques(model, st.torsion_pairs, tau_t)
    force = force + _apply_pair_torques(
        model, st.actuator_pairs, gates.actuator * model.actuator_torque
    )

    info, cjac = contact_state(model, q, qd, gates)
    fvec = jnp.stack([info.friction, info.normal], -1)
    force = force + jnp.einsum("kin,ki->n", cjac, fvec)
    # Friction acts at the arc's lowest point, radius r below the centre: torque r*F_t.
    tau_c = jnp.zeros(st.n_bodies + 1).at[_idx(st.contact_bodies, st.n_bodies)].add(
        model.contact_radius * info.friction
    )
    force = force + jnp.concatenate([jnp.zeros(2), tau_c[: st.n_bodies]])
    qdd = cholesky_solve(mm, force)
    return qdd, info


def vector_field(model: Model, y, gates: Gates):
    """d/dt of the state y = (q, qd)."""
    n = model.structure.n_q
    q, qd = y[:n], y[n:]
    qdd, _ = accelerations(model, q, qd, gates)
    return jnp.concatenate([qd, qdd])


def kinetic_energy(model: Model, y):
    n = model.structure.n_q
    q, qd = y[:n], y[n:]
    return 0.5 * qd @ mass_matrix(model, q) @ qd


def potential_energy(model: Model, y, gates: Gates | None = None):
    """Gravity + torsional springs (+ elastic contact energy of the contacts that
    `gates` switches on, if given; exact for the unsmoothed law)."""
    st = model.structure
    n = st.n_q
    q, qd = y[:n], y[n:]
    pts = _mass_points(model, q)
    g = model.ground.gravity_vector()
    v = -jnp.sum(point_masses(model) * (pts @ g))
    theta, _ = _torsion(model, q, qd)
    v = v + 0.5 * jnp.sum(model.torsion_k * (theta - model.torsion_theta0) ** 2)
    if gates is not None:
        info, _ = contact_state(model, q, qd, gates)
        gate = gates.contact[np.array(st.contact_feet, dtype=np.int32)]
        v = v + jnp.sum(gate * contact_elastic_energy(info.depth, model.law))
    return v


def total_energy(model: Model, y, gates: Gates | None = None):
    return kinetic_energy(model, y) + potential_energy(model, y, gates)


def foot_sums(model: Model, values):
    """Sum per-contact `values` over each foot: shape (n_feet,)."""
    st = model.structure
    onehot = np.zeros((st.n_feet, st.n_contacts))
    onehot[np.array(st.contact_feet), np.arange(st.n_contacts)] = 1.0
    return jnp.asarray(onehot) @ values


def foot_max(model: Model, values):
    st = model.structure
    return jnp.stack(
        [
            jnp.max(values[np.array([i for i, f in enumerate(st.contact_feet) if f == k])])
            for k in range(st.n_feet)
        ]
    )
