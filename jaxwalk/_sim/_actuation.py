r"""Event strategies of a powered walker with knees (the study's Example 3): knee locking, ankle
push-off and hip actuation, as rules of the general strategy mechanism (see
`jaxwalk._sim._strategies`). They read the walker's elements by index (set by the walker
that uses them) and switch actuator gates; each gate change makes the force law
jump, so the solver re-evaluates its first stage after it.

Per leg `i` (leg i carries foot i; 0 = left):

- [`KneeLock`][]: the knee-locking torque of leg i goes on when its knee stop makes
  contact (the stop's depth turns positive) while the walker is in single support,
  and off at foot i's foot-off event, so the knee is free for the next swing
  (`unlock = "foot_off"`), or already at the other foot's heel strike, so the
  trailing knee is free through the double support before its foot-off
  (`unlock = "heel_strike"`; at the foot-off where the rollout starts in that
  double support). Both knees start locked (a rollout starts at a
  footfall, both legs straight).
- [`AnkleActuation`][]: the ankle torque of foot i is armed when foot i becomes the
  only support (the other foot's foot-off), goes on at the first moment after that
  when the ankle is compressed ($\theta_a < \theta_{a0}$) and no longer being
  compressed further ($\dot\theta_a \ge 0$: the largest compression), and off at
  foot i's foot-off ("just after toe-off"). The trailing foot of the initial
  double support starts armed (a rollout starts at a footfall, DSLF or DSRF).
- [`HipActuation`][]: the hip torque that swings leg i forward goes on at the end
  of the double support in which leg i is the trailing leg (its foot-off, the
  start of the other foot's single support) and off once leg i's knee locks.

The order matters and is the walker's: phases, knee lock, ankle, hip, failure,
periodicity.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from .._physics._dynamics import Kinematics, _pair_angles, stop_state
from ._strategies import DSLF, DSRF, LFS, RFS, Strategy, index_problem

_SINGLE_OF = (LFS, RFS)  # single-support phase of foot i
_TRAILING_IN = (DSRF, DSLF)  # double-support phase in which leg i trails


def _set_gates(sw, idx, values):
    act = sw.actuator
    for k, v in zip(idx, values):
        act = act.at[k].set(jnp.asarray(v, dtype=act.dtype))
    return eqx.tree_at(lambda s: s.actuator, sw, act)


def _gates(sw, idx):
    return [sw.actuator[k] > 0.5 for k in idx]


@dataclasses.dataclass(frozen=True)
class KneeLock(Strategy):
    """Knee-locking torques (module doc). `stops[i]`, `locks[i]`: the knee stop and
    the lock actuator of leg i; `mode`: "events", "always" (locked throughout) or
    "never"; `unlock` (with "events"): "foot_off" or "heel_strike" (module doc)."""

    stops: tuple[int, ...]
    locks: tuple[int, ...]
    mode: str = "events"
    unlock: str = "foot_off"
    event_key = "knee_stop"

    def check(self, structure):
        nf, na = structure.n_feet, len(structure.actuator_pairs)
        return (index_problem("KneeLock.stops", self.stops, structure.n_stops,
                              "knee stops", nf)
                or index_problem("KneeLock.locks", self.locks, na, "actuators", nf))

    def event_values(self, model, opts, y):
        # the stops' depths: a knee reaches its stop where its depth turns positive
        if self.mode != "events":
            return jnp.zeros(0)
        n = model.structure.n_q
        stops = stop_state(Kinematics(model, y[:n], y[n:]))
        return jnp.stack([stops.depth[s] for s in self.stops])

    def init_memory(self, model):
        return {"knee_contact": jnp.ones(len(self.stops), dtype=bool)}

    def initial(self, model, opts, obs, sw):
        on = 0.0 if self.mode == "never" else 1.0
        return _set_gates(sw, self.locks, [on] * len(self.locks))

    def update(self, model, opts, step, sw):
        if self.mode != "events":
            return sw
        contact = step.obs.own[self.event_key]
        before = sw.memory["knee_contact"]
        single = (sw.phase == LFS) | (sw.phase == RFS)
        locked = _gates(sw, self.locks)
        new = []
        free = step.events.off
        if self.unlock == "heel_strike":  # also the other foot's heel strike, which
            # starts the double support leg i trails in (the first one's rollout
            # starts in it: that knee frees at its foot-off)
            free = free | (step.events.on[::-1] & (sw.phase == jnp.array(_TRAILING_IN)))
        for i in range(len(self.locks)):
            lock = jnp.where(free[i], False, locked[i])
            lock = jnp.where(single & contact[i] & ~before[i], True, lock)
            new.append(jnp.where(lock, 1.0, 0.0))
        sw = _set_gates(sw, self.locks, new)
        return eqx.tree_at(lambda s: s.memory, sw, {**sw.memory, "knee_contact": contact})


@dataclasses.dataclass(frozen=True)
class AnkleActuation(Strategy):
    """Ankle push-off torques (module doc). `ankles[i]`: the actuator of foot i;
    `springs[i]`: the torsional element of that ankle (its rest angle is the
    equilibrium theta_a0)."""

    ankles: tuple[int, ...]
    springs: tuple[int, ...]
    event_key = "ankle"

    def check(self, structure):
        nf, na = structure.n_feet, len(structure.actuator_pairs)
        return (index_problem("AnkleActuation.ankles", self.ankles, na, "actuators", nf)
                or index_problem("AnkleActuation.springs", self.springs,
                                 len(structure.torsion_pairs), "torsion springs", nf))

    def event_values(self, model, opts, y):
        # per ankle: its rate (> 0: no longer compressing further) and its
        # compression below the rest angle (> 0: compressed)
        st = model.structure
        n = st.n_q
        kin = Kinematics(model, y[:n], y[n:])
        angles = _pair_angles(kin, [st.torsion_pairs[k] for k in self.springs])
        rate = [thd for _, thd in angles]
        comp = [model.torsion_theta0[k] - th for k, (th, _) in zip(self.springs, angles)]
        return jnp.stack(rate + comp)

    def event_active(self, model, sw):
        # located only where an ankle is armed (its push-off can fire)
        armed = sw.memory["ankle_armed"]
        return jnp.concatenate([armed, armed])

    def init_memory(self, model):
        return {"ankle_armed": jnp.zeros(len(self.ankles), dtype=bool)}

    def initial(self, model, opts, obs, sw):
        # A rollout starts at a footfall: the trailing foot's ankle is armed (the
        # right one at a left footfall, DSLF; the left one at DSRF).
        trailing = jnp.where(sw.phase == DSRF, 0, 1)
        armed = jnp.arange(len(self.ankles)) == trailing
        return eqx.tree_at(lambda s: s.memory, sw, {**sw.memory, "ankle_armed": armed})

    def update(self, model, opts, step, sw):
        cond = step.obs.own[self.event_key]
        na = len(self.ankles)
        armed = sw.memory["ankle_armed"]
        on = _gates(sw, self.ankles)
        ev = step.events
        new_on, new_armed = [], []
        for i in range(len(self.ankles)):
            other = 1 - i
            arm = armed[i] | ((sw.phase == _SINGLE_OF[i]) & ev.off[other])
            fire = arm & cond[i] & cond[na + i]
            o = on[i] | fire
            o = jnp.where(ev.off[i], False, o)
            arm = jnp.where(fire | ev.off[i], False, arm)
            new_on.append(jnp.where(o, 1.0, 0.0))
            new_armed.append(arm)
        sw = _set_gates(sw, self.ankles, new_on)
        return eqx.tree_at(lambda s: s.memory, sw,
                           {**sw.memory, "ankle_armed": jnp.stack(new_armed)})


@dataclasses.dataclass(frozen=True)
class HipActuation(Strategy):
    """Hip torques (module doc). `hips[i]`: the actuator that swings leg i forward;
    `locks[i]`: leg i's knee-lock actuator. Put it after [`KneeLock`][]."""

    hips: tuple[int, ...]
    locks: tuple[int, ...]

    def check(self, structure):
        nf, na = structure.n_feet, len(structure.actuator_pairs)
        return (index_problem("HipActuation.hips", self.hips, na, "actuators", nf)
                or index_problem("HipActuation.locks", self.locks, na, "actuators", nf))

    def update(self, model, opts, step, sw):
        ev = step.events
        on = _gates(sw, self.hips)
        locked = _gates(sw, self.locks)
        new = []
        for i in range(len(self.hips)):
            other = 1 - i
            start = (sw.phase == _SINGLE_OF[other]) & ev.off[i]
            o = (on[i] | start) & ~locked[i]
            new.append(jnp.where(o, 1.0, 0.0))
        return _set_gates(sw, self.hips, new)
