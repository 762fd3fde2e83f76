r"""Energy accounting per step and per source (eq. 11 of the study).

Sources, for any walker of the builder (in this order, see [`source_names`][]):

- **gravity**: work of gravity on the walker, $\sum_k m_k\, g \cdot v_k$ (input);
- **actuators**: $u\,\tau\,(\dot\varphi_a - \dot\varphi_b)$ per actuator (input;
  the knee locks of the kneed walker are actuators too, passive ones);
- **damping** of each torsional element: $c\,\dot\theta^2$ (ankles: $c_a(\omega_
  \mathrm{leg} - \omega_\mathrm{foot})^2$);
- **stop damping** of each joint stop (the knee stops): the Hunt-Crossley force
  minus its elastic part times the depth rate, as for the contacts below;
- **contact damping** of each contact: the normal force minus its elastic part
  times the penetration rate, $(F_n - k_c\delta^{1.5})\dot\delta$; this is
  $c_c\delta^{1.5}\dot\delta^2$ while $F_n > 0$ and $-k_c\delta^{1.5}\dot\delta$ (the
  elastic energy given up without doing work) while the force is clipped to zero
  with the contact on, as the study; plus the elastic energy a contact holds when a
  strategy switches it off (or gains when switched on);
- **friction** of each contact: $|F_t v_t|$.

Losses are positive. Stored mechanical energy (kinetic, springs, elastic contact
energy of the contacts switched on) then changes over any interval by the input
work minus the losses; over a periodic step the change is zero, so the gravity
work equals the dissipation of a passive walker and its mechanical cost of
transport is sin(gamma).

[`EnergyAccounting`][] is a strategy that integrates the source powers along a
rollout (Simpson's rule on every accepted step, its midpoint from the solver's
dense output: fifth order, like the step) and keeps the cumulative energies at
the last two Poincare sections. Add it to a model with [`with_energy`][].
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from .._physics._contact import contact_elastic_energy
from .._physics._dynamics import (
    Kinematics,
    _contacts,
    _mass_points,
    _pair_angles,
    actuator_torques,
    kinetic_energy,
    stop_elastic,
    stop_state,
)
from .._physics._model import Model
from .._physics._smooth import smooth_relu
from ._strategies import Strategy, gates_of


def source_names(structure) -> tuple[str, ...]:
    """Names of the energy sources of a model structure (see the module doc)."""
    return (
        ("gravity",)
        + tuple(f"{n} actuator" for n in structure.actuator_names)
        + tuple(f"{n} damping" for n in structure.torsion_names)
        + tuple(f"{n} damping" for n in structure.stop_names)
        + tuple(f"{n} contact damping" for n in structure.contact_names)
        + tuple(f"{n} friction" for n in structure.contact_names)
    )


def n_inputs(structure) -> int:
    """How many of the first sources are inputs (gravity and the actuators)."""
    return 1 + len(structure.actuator_pairs)


def powers(model: Model, y, gates):
    """Powers of the sources at state `y` under `gates` (W; inputs as work done
    on the walker, losses positive), shape `(n_sources,)`."""
    st = model.structure
    n = st.n_q
    q, qd = y[:n], y[n:]
    kin = Kinematics(model, q, qd)
    gx, gy = model.ground.gravity_vector()
    p_grav = 0.0
    for m, p in _mass_points(kin):
        vx, vy = kin.velocity(p)
        p_grav = p_grav + m * (gx * vx + gy * vy)
    out = [p_grav]
    taus = actuator_torques(kin, gates)
    for tau, (_, thd) in zip(taus, _pair_angles(kin, st.actuator_pairs)):
        out.append(tau * thd)
    for k, (_, thd) in enumerate(_pair_angles(kin, st.torsion_pairs)):
        out.append(model.torsion_c[k] * thd * thd)
    stops = stop_state(kin)
    if stops is not None:
        d = smooth_relu(stops.depth, model.law.smooth_depth)
        damping = (stops.force - model.stop_k * d * jnp.sqrt(d)) * stops.depth_rate
        out.extend([damping[i] for i in range(st.n_stops)])
    _, info = _contacts(kin, gates)
    if info is not None:
        law = model.law
        gate = gates.contact[jnp.asarray(st.contact_feet, dtype=jnp.int32)]
        d = smooth_relu(info.depth, law.smooth_depth)
        elastic = gate * law.k_c * d * jnp.sqrt(d)
        damping = (info.normal - elastic) * info.depth_rate
        friction = -info.friction * info.slip
        out.extend([damping[i] for i in range(st.n_contacts)])
        out.extend([friction[i] for i in range(st.n_contacts)])
    return jnp.stack([jnp.asarray(v, dtype=float) + 0.0 * y[0] for v in out])


def contact_elastic(model: Model, y, gates):
    """Elastic energy held by each contact under `gates`, shape `(n_contacts,)`."""
    st = model.structure
    n = st.n_q
    _, info = _contacts(Kinematics(model, y[:n], y[n:]), gates)
    gate = gates.contact[jnp.asarray(st.contact_feet, dtype=jnp.int32)]
    return gate * contact_elastic_energy(info.depth, model.law)


def stored_energy(model: Model, y, gates):
    """Kinetic energy + torsional springs + joint stops + elastic energy of the
    contacts that `gates` switches on (gravity apart: its work is a source)."""
    st = model.structure
    n = st.n_q
    kin = Kinematics(model, y[:n], y[n:])
    v = kinetic_energy(model, y) + stop_elastic(kin)
    for k, (th, _) in enumerate(_pair_angles(kin, st.torsion_pairs)):
        v = v + 0.5 * model.torsion_k[k] * (th - model.torsion_theta0[k]) ** 2
    return v + jnp.sum(contact_elastic(model, y, gates))


@dataclasses.dataclass(frozen=True)
class EnergyAccounting(Strategy):
    """Integrates the source powers along the rollout; memory (all `(n_sources,)`
    unless noted): `energy` cumulative since the start, `energy_sections (2, ns)`
    the cumulative energy at the previous and at the latest Poincare section,
    `positive_work (na,)` and `positive_sections (2, na)` the same for the
    positive part of each actuator's power,
    `energy_steps` the step count they belong to, `t_single` the time at which the
    walker first entered single support, `t_double` the time spent in double
    support (integration steps that end in it). Put it after the phase
    bookkeeping."""

    changes_gates = False

    def init_memory(self, model):
        ns = len(source_names(model.structure))
        na = len(model.structure.actuator_pairs)
        return {
            "energy": jnp.zeros(ns), "energy_sections": jnp.zeros((2, ns)),
            "positive_work": jnp.zeros(na), "positive_sections": jnp.zeros((2, na)),
            "energy_steps": jnp.asarray(0, dtype=jnp.int32),
            "t_single": jnp.asarray(jnp.nan),
            "t_double": jnp.asarray(0.0),
        }

    def update(self, model, opts, step, sw):
        st = model.structure
        mem = sw.memory
        t0, t1 = step.t0, step.obs.t
        h = t1 - t0
        g = step.gates
        y_mid = step.interpolation.evaluate(t0 + 0.5 * h)
        p0 = powers(model, step.y0, g.at(model, t0))
        pm = powers(model, y_mid, g.at(model, t0 + 0.5 * h))
        p1 = powers(model, step.obs.y, g.at(model, t1))
        gained = h / 6.0 * (p0 + 4.0 * pm + p1)
        n_in = n_inputs(st)
        pos = lambda p: jnp.maximum(p[1:n_in], 0.0)  # noqa: E731
        gained_pos = h / 6.0 * (pos(p0) + 4.0 * pos(pm) + pos(p1))
        # Elastic energy lost (or gained) when the contacts were switched.
        new = gates_of(sw)
        jump = contact_elastic(model, step.obs.y, g) - contact_elastic(model, step.obs.y, new)
        i_cd = n_in + len(st.torsion_pairs) + st.n_stops
        gained = gained.at[i_cd: i_cd + st.n_contacts].add(jnp.where(h > 0, jump, 0.0))
        before = mem["energy"]
        after = before + gained
        new_section = sw.n_steps > mem["energy_steps"]
        frac = jnp.where(h > 0, (sw.last_t - t0) / jnp.where(h > 0, h, 1.0), 1.0)
        at_section = before + jnp.clip(frac, 0.0, 1.0) * gained
        sections = jnp.where(new_section, jnp.stack([mem["energy_sections"][1], at_section]),
                             mem["energy_sections"])
        pos_before = mem["positive_work"]
        pos_at = pos_before + jnp.clip(frac, 0.0, 1.0) * gained_pos
        pos_sections = jnp.where(
            new_section, jnp.stack([mem["positive_sections"][1], pos_at]),
            mem["positive_sections"])
        single = (sw.phase == 1) | (sw.phase == 3)
        t_single = jnp.where(jnp.isnan(mem["t_single"]) & single, t1, mem["t_single"])
        memory = {**mem, "energy": after, "energy_sections": sections,
                  "positive_work": pos_before + gained_pos,
                  "positive_sections": pos_sections,
                  "energy_steps": sw.n_steps, "t_single": t_single,
                  "t_double": mem["t_double"] + jnp.where(single, 0.0, h)}
        return eqx.tree_at(lambda s: s.memory, sw, memory)


def with_energy(model: Model) -> Model:
    """The model with [`EnergyAccounting`][] added after its strategies."""
    st = model.structure
    if any(isinstance(s, EnergyAccounting) for s in st.strategies):
        return model
    st2 = dataclasses.replace(st, strategies=st.strategies + (EnergyAccounting(),))
    return dataclasses.replace(model, structure=st2)
