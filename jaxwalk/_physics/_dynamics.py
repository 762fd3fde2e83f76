r"""Equations of motion of a [`Model`][], as pure functions.

With absolute body angles, every point of the tree sits at
$p = p_\mathrm{hip} + c + \sum_j r_j$, one vector $r_j = R(\varphi_j) a_j$ per body
$j$ on its path from the hip ($a_j$: the next joint, or the point itself, in body
$j$'s frame). Hence, exactly and for any walker made with the builder,

$$\frac{\partial p}{\partial (x, y)} = I,\qquad
\frac{\partial p}{\partial \varphi_j} = r_j^\perp = (-r_{j,y}, r_{j,x}),\qquad
a^0 = \dot J \dot q = -\sum_j \dot\varphi_j^2 r_j .$$

The kinetic energy $T = \tfrac12\sum_k m_k |J_k\dot q|^2 + \tfrac12\sum_b I_b
\dot\varphi_b^2$ gives Lagrange's equations

$$M(q)\,\ddot q = \sum_k m_k J_k^\top (g - a_k^0) + Q_\mathrm{joint} +
Q_\mathrm{contact} + Q_\mathrm{act},\qquad M = \sum_k m_k J_k^\top J_k +
\mathrm{diag}(0, 0, I_b).$$

Everything is written as scalar expressions over the static structure (at trace
time), so that under `jax.vmap` each becomes one fused vector operation over the
batch instead of thousands of tiny matrix products; the tests check $M$ against the
Hessian of $T$ obtained by autodiff and the motion against an independent scipy
integration.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._contact import (
    contact_elastic_energy,
    elastic_energy,
    friction_coefficient,
    hunt_crossley,
    normal_force,
)
from ._linalg import cholesky_solve, materialize
from ._model import HIP, Model


class Gates(eqx.Module):
    """What the strategies switch, as read by the force laws.

    - `contact (n_feet,)`: 1 where a foot's contacts are on, 0 where off.
    - `actuator (n_actuators,)`: gate of each actuator torque, in [-1, 1].
    - `actuator_from`, `actuator_t (n_actuators,)` (optional): the gate's value
      just before its last change and the time of that change (s). An actuator
      with a release time (`Model.actuator_release` > 0) whose gate was lowered
      moves from `actuator_from` to `actuator` along [`release_ramp`][] over that
      time, so the torque falls smoothly ([`Gates.at`][] gives the gates at a
      time); raised gates, and every gate without a release time, take their value
      at once. None (the default): every gate at once.
    """

    contact: Float[Array, " nf"]
    actuator: Float[Array, " na"]
    actuator_from: Float[Array, " na"] | None = None
    actuator_t: Float[Array, " na"] | None = None

    def at(self, model: Model, t) -> Gates:
        """The gates the force laws read at time `t` (s): `actuator` with each
        lowered gate of an actuator with a release time still on its ramp; the
        same object where there is nothing to ramp."""
        if self.actuator_from is None or not self.actuator.shape[0]:
            return self
        dt = model.actuator_release
        s = (t - self.actuator_t) / jnp.where(dt > 0, dt, 1.0)
        ramping = (dt > 0) & (self.actuator < self.actuator_from) & (s < 1.0)
        value = self.actuator + (self.actuator_from - self.actuator) * release_ramp(s)
        return Gates(contact=self.contact, actuator=jnp.where(ramping, value, self.actuator))

    @classmethod
    def all_on(cls, structure) -> Gates:
        """Every foot's contacts on, every actuator off (a walker's `Structure`)."""
        return cls(contact=jnp.ones(structure.n_feet),
                   actuator=jnp.zeros(len(structure.actuator_pairs)))


def release_ramp(s):
    r"""The share of a lowered gate's old value still on at the fraction `s` of
    its release time: $1 - (10 s^3 - 15 s^4 + 6 s^5)$ on $[0, 1]$ (1 before, 0
    after). Its first and second derivatives vanish at both ends, so the torque,
    and the vector field, stay twice differentiable in time through a release."""
    s = jnp.clip(s, 0.0, 1.0)
    return 1.0 - s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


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


class _Point:
    """A point of the tree: world position and its per-body arm vectors."""

    __slots__ = ("x", "y", "terms")

    def __init__(self, x, y, terms):
        self.x, self.y, self.terms = x, y, terms


class Kinematics:
    """Kinematics of a model at (q, qd), as scalar expressions (see module doc)."""

    def __init__(self, model: Model, q, qd=None):
        st = model.structure
        self.model = model
        self.nb = st.n_bodies
        self.q, self.qd = q, qd
        phi = [q[2 + b] for b in range(self.nb)]
        # Each sine and cosine computed once, not inside every fused consumer.
        self.cos, self.sin = materialize(
            ([jnp.cos(p) for p in phi], [jnp.sin(p) for p in phi])
        )
        self.omega = None if qd is None else [qd[2 + b] for b in range(self.nb)]
        # Joint of body b: hip + const[b] + sum of terms[b].
        self._const, self._terms = [], []
        for b, parent in enumerate(st.parents):
            ax, ay = model.attach[b, 0], model.attach[b, 1]
            if parent == HIP:
                self._const.append((ax, ay))
                self._terms.append([])
            else:
                self._const.append(self._const[parent])
                self._terms.append(self._terms[parent] + [(parent, *self.rotate(parent, ax, ay))])

    def rotate(self, b, lx, ly):
        c, s = self.cos[b], self.sin[b]
        return c * lx - s * ly, s * lx + c * ly

    def point(self, body, lx, ly) -> _Point:
        q = self.q
        if body == HIP:
            return _Point(q[0] + lx, q[1] + ly, [])
        terms = self._terms[body] + [(body, *self.rotate(body, lx, ly))]
        cx, cy = self._const[body]
        x = q[0] + cx + sum(t[1] for t in terms)
        y = q[1] + cy + sum(t[2] for t in terms)
        return _Point(x, y, terms)

    def velocity(self, p: _Point):
        qd, w = self.qd, self.omega
        vx = qd[0] - sum(w[j] * ry for j, _, ry in p.terms)
        vy = qd[1] + sum(w[j] * rx for j, rx, _ in p.terms)
        return vx, vy

    def accel0(self, p: _Point):
        """Velocity-product acceleration of the point (its acceleration at qdd = 0)."""
        w = self.omega
        ax = -sum(w[j] * w[j] * rx for j, rx, _ in p.terms)
        ay = -sum(w[j] * w[j] * ry for j, _, ry in p.terms)
        return ax, ay

    @staticmethod
    def jacobian_columns(p: _Point) -> dict:
        """Nonzero columns {body j: (dx/dphi_j, dy/dphi_j)} of the point's Jacobian."""
        cols = {}
        for j, rx, ry in p.terms:
            cx, cy = cols.get(j, (0.0, 0.0))
            cols[j] = (cx - ry, cy + rx)
        return cols


def _mass_points(kin: Kinematics):
    model = kin.model
    st = model.structure
    pts = []
    for b in range(st.n_bodies):
        pts.append((model.mass[b], kin.point(b, model.com[b, 0], model.com[b, 1])))
    for i, b in enumerate(st.lumped_bodies):
        pts.append(
            (model.lumped_mass[i], kin.point(b, model.lumped_pos[i, 0], model.lumped_pos[i, 1]))
        )
    return pts


def _mass_matrix_rows(kin: Kinematics, pts):
    """M as a list of lists of scalars (symmetric)."""
    model = kin.model
    nb = kin.nb
    n = 2 + nb
    mm = [[0.0] * n for _ in range(n)]
    total = sum(m for m, _ in pts)
    mm[0][0] = total
    mm[1][1] = total
    for m, p in pts:
        cols = Kinematics.jacobian_columns(p)
        for j, (jx, jy) in cols.items():
            mm[0][2 + j] = mm[0][2 + j] + m * jx
            mm[1][2 + j] = mm[1][2 + j] + m * jy
            for i, (ix, iy) in cols.items():
                if i <= j:
                    mm[2 + i][2 + j] = mm[2 + i][2 + j] + m * (ix * jx + iy * jy)
    for b in range(nb):
        mm[2 + b][2 + b] = mm[2 + b][2 + b] + model.inertia[b]
    for i in range(n):
        for j in range(i):
            mm[i][j] = mm[j][i]
    return mm


def _add_point_force(force, p: _Point, fx, fy):
    force[0] = force[0] + fx
    force[1] = force[1] + fy
    for j, (jx, jy) in Kinematics.jacobian_columns(p).items():
        force[2 + j] = force[2 + j] + jx * fx + jy * fy


def _pair_angles(kin: Kinematics, pairs):
    out = []
    for a, b in pairs:
        th = (kin.q[2 + a] if a != HIP else 0.0) - (kin.q[2 + b] if b != HIP else 0.0)
        thd = (kin.qd[2 + a] if a != HIP else 0.0) - (kin.qd[2 + b] if b != HIP else 0.0)
        out.append((th, thd))
    return out


def _add_pair_torque(force, a, b, tau):
    if a != HIP:
        force[2 + a] = force[2 + a] + tau
    if b != HIP:
        force[2 + b] = force[2 + b] - tau


def _contacts(kin: Kinematics, gates: Gates):
    """Contact quantities (lists of scalars) and the points of the arc centres."""
    model = kin.model
    st = model.structure
    law, ground = model.law, model.ground
    rows = []
    for i, b in enumerate(st.contact_bodies):
        r = model.contact_radius[i]
        p = kin.point(b, model.contact_pos[i, 0], model.contact_pos[i, 1])
        vx, vy = kin.velocity(p)
        depth = r - (p.y - ground.height(p.x))
        depth_rate = -vy
        slip = vx + (kin.omega[b] if b != HIP else 0.0) * r
        rows.append((p, depth, depth_rate, slip, gates.contact[st.contact_feet[i]]))
    if not rows:
        return [], None
    depth = jnp.stack([r[1] for r in rows])
    rate = jnp.stack([r[2] for r in rows])
    slip = jnp.stack([r[3] for r in rows])
    gate = jnp.stack([r[4] for r in rows])
    fn = normal_force(depth, rate, law) * gate
    ft = -friction_coefficient(slip, law) * fn
    info = ContactInfo(
        depth=depth, depth_rate=rate, slip=slip, normal=fn, friction=ft,
        x=jnp.stack([r[0].x for r in rows]),
    )
    return [r[0] for r in rows], info


def _line_angle(kin: Kinematics, body, tip):
    """Absolute angle (from the downward vertical, as a body angle) of the line
    from the joint of `body` to the joint of `tip`."""
    p0, p1 = kin.point(body, 0.0, 0.0), kin.point(tip, 0.0, 0.0)
    return jnp.arctan2(p1.x - p0.x, p0.y - p1.y)


def actuator_angles(kin: Kinematics):
    """The angle each actuator's law reads: the relative angle of its pair, or the
    angle between its two lines (`Structure.actuator_lines`), weighed against the
    pair's by `Model.actuator_line_weight` w as `lines + (1 - w) (pair - lines)`
    (at w = 1 the lines' angle exactly: 0 times a finite number is 0)."""
    model = kin.model
    st = model.structure
    lines = st.actuator_lines or (None,) * len(st.actuator_pairs)
    out = []
    for k, ((a, b), line, (th, _)) in enumerate(zip(st.actuator_pairs, lines,
                                                    _pair_angles(kin, st.actuator_pairs))):
        if line is not None:
            th_lines = _line_angle(kin, a, line[0]) - _line_angle(kin, b, line[1])
            th = th_lines + (1.0 - model.actuator_line_weight[k]) * (th - th_lines)
        out.append(th)
    return out


def actuator_torques(kin: Kinematics, gates: Gates):
    """Gated torque of each actuator (on body a of its pair; -tau on b), from its
    law (`jaxwalk._physics._model.ACTUATOR_LAWS`) on its angle ([`actuator_angles`][])."""
    model = kin.model
    st = model.structure
    out = []
    for k, th in enumerate(actuator_angles(kin)):
        law = st.actuator_laws[k]
        big_t, r, th0 = model.actuator_torque[k], model.actuator_rate[k], model.actuator_theta0[k]
        if law == "constant":
            tau = big_t
        elif law == "exp_lock":
            tau = -big_t * jnp.exp(-r * (th - th0))
        elif law == "push_spring":
            tau = jnp.maximum(-r * (th - th0), 0.0)
        else:  # pragma: no cover - the builder checks the law names
            raise ValueError(f"unknown actuator law {law!r}")
        out.append(gates.actuator[k] * tau)
    return out


class StopInfo(eqx.Module):
    """Per-stop quantities (each `(n_stops,)`): `depth` past the plane (m, > 0 in
    contact), its rate `depth_rate` (m/s), the normal `force` (N) and the `torque`
    it applies to body b of the pair (N m; -torque on a)."""

    depth: Array
    depth_rate: Array
    force: Array
    torque: Array


def stop_state(kin: Kinematics) -> StopInfo | None:
    r"""The joint stops at the kinematics' state. With $\psi = \varphi_b -
    \varphi_a$ and $r = R(\psi) p$ (the stop point from the joint, in a's frame),
    the depth is $n \cdot r$, its rate $n \cdot r^\perp \dot\psi$, and the force
    $-F_n n$ on b at the point is the torque $-F_n (r \times n)$ on b."""
    model = kin.model
    st = model.structure
    if not st.stop_pairs:
        return None
    rows = []
    for s, (a, b) in enumerate(st.stop_pairs):
        ca, sa, cb, sb = kin.cos[a], kin.sin[a], kin.cos[b], kin.sin[b]
        c, si = cb * ca + sb * sa, sb * ca - cb * sa
        px, py = model.stop_pos[s, 0], model.stop_pos[s, 1]
        nx, ny = model.stop_normal[s, 0], model.stop_normal[s, 1]
        rx, ry = c * px - si * py, si * px + c * py
        psid = kin.qd[2 + b] - kin.qd[2 + a]
        rows.append((nx * rx + ny * ry, (ny * rx - nx * ry) * psid, rx * ny - ry * nx))
    depth = jnp.stack([r[0] for r in rows])
    rate = jnp.stack([r[1] for r in rows])
    arm = jnp.stack([r[2] for r in rows])
    law = model.law
    fn = hunt_crossley(depth, rate, model.stop_k, model.stop_c, law.smooth_depth,
                       law.smooth_rate)
    return StopInfo(depth=depth, depth_rate=rate, force=fn, torque=-fn * arm)


def accelerations(model: Model, q, qd, gates: Gates):
    """qdd and the [`ContactInfo`][] at (q, qd) under `gates`."""
    st = model.structure
    kin = Kinematics(model, q, qd)
    pts = _mass_points(kin)
    mm = _mass_matrix_rows(kin, pts)
    gx, gy = model.ground.gravity_vector()
    force = [0.0] * st.n_q
    for m, p in pts:
        ax, ay = kin.accel0(p)
        _add_point_force(force, p, m * (gx - ax), m * (gy - ay))
    for k, ((a, b), (th, thd)) in enumerate(zip(st.torsion_pairs, _pair_angles(kin, st.torsion_pairs))):
        tau = -model.torsion_k[k] * (th - model.torsion_theta0[k]) - model.torsion_c[k] * thd
        _add_pair_torque(force, a, b, tau)
    for (a, b), tau in zip(st.actuator_pairs, actuator_torques(kin, gates)):
        _add_pair_torque(force, a, b, tau)
    stops = stop_state(kin)
    for s, (a, b) in enumerate(st.stop_pairs):
        _add_pair_torque(force, b, a, stops.torque[s])
    centres, info = _contacts(kin, gates)
    for i, p in enumerate(centres):
        ft, fn = info.friction[i], info.normal[i]
        _add_point_force(force, p, ft, fn)
        b = st.contact_bodies[i]
        if b != HIP:  # friction acts radius r below the arc centre: torque r * F_t
            force[2 + b] = force[2 + b] + model.contact_radius[i] * ft
    # M's lower triangle (what the solve reads) and the force computed once (see
    # Kinematics); the solve then reads them.
    n = st.n_q
    low, force = materialize(([mm[i][j] for i in range(n) for j in range(i + 1)], force))
    qdd = cholesky_solve([low[i * (i + 1) // 2:(i + 1) * (i + 2) // 2] for i in range(n)],
                         force)
    return qdd, info


def contact_state(model: Model, q, qd, gates: Gates) -> ContactInfo:
    """The [`ContactInfo`][] at (q, qd) under `gates`."""
    return _contacts(Kinematics(model, q, qd), gates)[1]


def vector_field(model: Model, y, gates: Gates):
    """d/dt of the state y = (q, qd)."""
    n = model.structure.n_q
    q, qd = y[:n], y[n:]
    qdd, _ = accelerations(model, q, qd, gates)
    return jnp.concatenate([qd, qdd])


# [`vector_field`][] and [`contact_state`][] as programs of their own, for the
# rollouts, which call them many times per step (every Runge-Kutta stage, the
# strategies' observation and their reads of the contacts): inside a traced
# program each is then traced once per argument signature however often it is
# called, and XLA inlines the calls: tracing a rollout program is several times
# faster, its compilation the same (benchmarks/README.md, "Design
# measurements").
vector_field_traced_once = jax.jit(vector_field)
contact_state_traced_once = jax.jit(contact_state)


def mass_matrix(model: Model, q):
    """M(q), shape (n_q, n_q)."""
    kin = Kinematics(model, q)
    rows = _mass_matrix_rows(kin, _mass_points(kin))
    n = len(rows)
    zero = jnp.zeros_like(q[0])
    return jnp.stack([jnp.stack([rows[i][j] + zero for j in range(n)]) for i in range(n)])


def guard_points(model: Model, q):
    st = model.structure
    kin = Kinematics(model, q)
    pts = [kin.point(b, model.guard_pos[i, 0], model.guard_pos[i, 1])
           for i, b in enumerate(st.guard_bodies)]
    return jnp.stack([jnp.stack([p.x, p.y]) for p in pts])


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
    kin = Kinematics(model, q, qd)
    gx, gy = model.ground.gravity_vector()
    v = -sum(m * (p.x * gx + p.y * gy) for m, p in _mass_points(kin))
    for k, (th, _) in enumerate(_pair_angles(kin, st.torsion_pairs)):
        v = v + 0.5 * model.torsion_k[k] * (th - model.torsion_theta0[k]) ** 2
    v = v + stop_elastic(kin)
    if gates is not None:
        _, info = _contacts(kin, gates)
        gate = gates.contact[np.array(st.contact_feet, dtype=np.int32)]
        v = v + jnp.sum(gate * contact_elastic_energy(info.depth, model.law))
    return v


def stop_elastic(kin: Kinematics):
    """Elastic energy held by the joint stops (J)."""
    stops = stop_state(kin)
    if stops is None:
        return 0.0
    return jnp.sum(elastic_energy(stops.depth, kin.model.stop_k))


def total_energy(model: Model, y, gates: Gates | None = None):
    return kinetic_energy(model, y) + potential_energy(model, y, gates)


def foot_sums(model: Model, values):
    """Sum per-contact `values` over each foot: shape (n_feet,)."""
    st = model.structure
    return jnp.stack(
        [sum(values[i] for i, f in enumerate(st.contact_feet) if f == k)
         for k in range(st.n_feet)]
    )


def foot_deepest(model: Model, depth, values):
    """Per foot, `values` (per contact) at the foot's deepest contact by `depth`
    (the first of equals): shape (n_feet,)."""
    st = model.structure
    out = []
    for k in range(st.n_feet):
        idx = [i for i, f in enumerate(st.contact_feet) if f == k]
        d, v = depth[idx[0]], values[idx[0]]
        for i in idx[1:]:
            deeper = depth[i] > d
            d, v = jnp.where(deeper, depth[i], d), jnp.where(deeper, values[i], v)
        out.append(v)
    return jnp.stack(out)


def foot_max(model: Model, values):
    st = model.structure
    out = []
    for k in range(st.n_feet):
        idx = [i for i, f in enumerate(st.contact_feet) if f == k]
        v = values[idx[0]]
        for i in idx[1:]:
            v = jnp.maximum(v, values[i])
        out.append(v)
    return jnp.stack(out)
