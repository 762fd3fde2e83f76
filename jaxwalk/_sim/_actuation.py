r"""Event strategies of a powered walker with knees (the study's Example 3): knee locking, ankle
push-off and hip actuation, as rules of the general strategy mechanism (see
`jaxwalk._sim._strategies`). They read the walker's elements by index (set by the walker
that uses them) and switch actuator gates; each gate change makes the force law
jump, so the solver re-evaluates its first stage after it.

Per leg `i` (leg i carries foot i; 0 = left):

- [`KneeLock`][]: the knee-locking torque of leg i goes on when its knee stop makes
  contact (the stop's depth turns positive) while the walker is in single support,
  and goes off (`unlock`):
  - `"foot_off"`: at foot i's foot-off event, so the knee is free for the next
    swing;
  - `"heel_strike"`: already at the other foot's heel strike, so the trailing
    knee is free through the double support before its foot-off (at the foot-off
    where the rollout starts in that double support);
  - `"impact_end"`: at foot i's foot-off, but never before the other foot's
    heel strike is over: from that foot's foot-on until its deepest contact
    stops compressing (its depth rate turns to zero), the trailing knee stays
    locked, as a rigid model keeps both knees locked through the impulse; a
    foot that unloads at the start of the impulse frees its knee at the
    compression's end;
  - `"quiet"`: at foot i's foot-off, or after it, at the first moment the knee is
    quiet: its relative rate (shank against thigh) below the lock actuator's
    `quiet_rate` (`ModelBuilder.actuator(quiet_rate=...)`, traced), so a knee
    still rattling against its stop after the heel strike's impulse is not
    freed in mid-motion. A knee that is still not quiet when its foot lands
    again stays locked (a stiff-legged swing).

  Both knees start locked at a footfall (both legs straight). Where the lock
  actuator has a release time (`ModelBuilder.actuator(release_time=...)`), its
  torque falls along a smooth ramp after the release instead of at once, so the
  energy the stop holds is not thrown into the swing.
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
periodicity. Each reads what the ones before it set (`Strategy.after` says
which; a walker of the user's own with them out of order is refused).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from .._physics._dynamics import Kinematics, _pair_angles, stop_state
from ._options import KNEE_UNLOCK
from ._strategies import (
    DSLF,
    DSRF,
    LFS,
    RFS,
    START_KEY,
    Strategy,
    index_problem,
    landing_compression,
    set_mark,
)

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
    "never"; `unlock` (with "events"): one of `KNEE_UNLOCK` (module doc).

    Event functions (`event_key = "knee_stop"`): the stops' depths (a knee
    reaches its stop where its depth turns positive) and, with `"impact_end"`,
    minus each foot's [`landing_compression`][] (an impact ends where it turns
    positive), with `"quiet"` each lock's quiet rate minus the magnitude of its
    pair's relative rate (the knee is quiet where it turns positive), located
    only while a knee waits for it. Memory: `knee_contact` (each stop in contact
    after the last step), with `"impact_end"` `knee_hold` (leg i's knee held
    locked through the other foot's impact), with `"quiet"` `knee_wait` (leg
    i's foot is off and its knee waits to be quiet)."""

    stops: tuple[int, ...]
    locks: tuple[int, ...]
    mode: str = "events"
    unlock: str = "foot_off"
    event_key = "knee_stop"
    after = (("PhaseBookkeeping", "the phase of this step"),)
    marks = ("knee_lock", "knee_release")

    def check(self, structure):
        nf, na = structure.n_feet, len(structure.actuator_pairs)
        if self.unlock not in KNEE_UNLOCK:
            return f"KneeLock.unlock {self.unlock!r}: one of {', '.join(KNEE_UNLOCK)}"
        return (index_problem("KneeLock.stops", self.stops, structure.n_stops,
                              "knee stops", nf)
                or index_problem("KneeLock.locks", self.locks, na, "actuators", nf))

    def _impact(self):
        return self.mode == "events" and self.unlock == "impact_end"

    def _quiet(self):
        return self.mode == "events" and self.unlock == "quiet"

    def event_values(self, model, opts, y):
        if self.mode != "events":
            return jnp.zeros(0)
        st = model.structure
        n = st.n_q
        kin = Kinematics(model, y[:n], y[n:])
        stops = stop_state(kin)
        depth = jnp.stack([stops.depth[s] for s in self.stops])
        if self._impact():
            return jnp.concatenate([depth, -landing_compression(model, y)])
        if self._quiet():
            rates = jnp.stack([thd for _, thd in _pair_angles(
                kin, [st.actuator_pairs[k] for k in self.locks])])
            limit = jnp.stack([model.actuator_quiet_rate[k] for k in self.locks])
            # inf (no wait): always quiet, with a finite value to locate on
            quiet = jnp.where(jnp.isfinite(limit), limit - jnp.abs(rates), 1.0)
            return jnp.concatenate([depth, quiet])
        return depth

    def event_active(self, model, sw):
        if self._impact():
            hold = sw.memory["knee_hold"]
            # leg i's knee waits for the end of the other foot's impact
            return jnp.concatenate([jnp.ones_like(hold), hold[::-1]])
        if self._quiet():
            wait = sw.memory["knee_wait"]  # leg i's knee waits to be quiet
            return jnp.concatenate([jnp.ones_like(wait), wait])
        return None

    def init_memory(self, model):
        mem = {"knee_contact": jnp.ones(len(self.stops), dtype=bool)}
        if self._impact():
            mem["knee_hold"] = jnp.zeros(len(self.stops), dtype=bool)
        if self._quiet():
            mem["knee_wait"] = jnp.zeros(len(self.stops), dtype=bool)
        return mem

    def initial(self, model, opts, obs, sw):
        # at a footfall both knees are locked; from the state (events), a leg
        # whose foot bears no load swings with its knee free
        n = len(self.locks)
        on = jnp.full(n, 0.0 if self.mode == "never" else 1.0)
        if self.mode == "events":
            on = jnp.where(sw.memory[START_KEY] & ~obs.loaded, 0.0, on)
        sw = _set_gates(sw, self.locks, list(on))
        if not self._impact():
            return sw
        # in a double support the trailing knee (the right one in DSLF) is held
        # through the landing foot's impact
        double = (sw.phase == DSLF) | (sw.phase == DSRF)
        hold = double & (jnp.arange(n) == jnp.where(sw.phase == DSRF, 0, 1))
        return eqx.tree_at(lambda s: s.memory, sw, {**sw.memory, "knee_hold": hold})

    def update(self, model, opts, step, sw):
        if self.mode != "events":
            return sw
        nl = len(self.locks)
        own = step.obs.own[self.event_key]
        contact = own[:nl]
        before = sw.memory["knee_contact"]
        single = (sw.phase == LFS) | (sw.phase == RFS)
        locked = _gates(sw, self.locks)
        ev = step.events
        # the other foot's heel strike, which starts the double support leg i
        # trails in (the phases are updated before this strategy)
        strike = ev.on[::-1] & (sw.phase == jnp.array(_TRAILING_IN))
        free = ev.off
        memory = dict(sw.memory)
        if self.unlock == "heel_strike":
            free = free | strike
        elif self.unlock == "impact_end":
            hold = sw.memory["knee_hold"] | strike
            over = hold & own[nl:][::-1]  # the other foot no longer compressing
            hold = hold & ~over
            free = (free & ~hold) | (over & ~step.obs.loaded)
            memory["knee_hold"] = hold
        elif self.unlock == "quiet":
            quiet = own[nl:]
            # from its foot's foot-off (its knee still locked) until the knee is
            # quiet; a landing of that foot ends the wait with the knee locked
            wait = (sw.memory["knee_wait"] | (ev.off & jnp.stack(locked))) & ~ev.on
            free = wait & quiet
            memory["knee_wait"] = wait & ~quiet
        new, locking, freeing = [], [], []
        for i in range(nl):
            lock = jnp.where(free[i], False, locked[i])
            lock = jnp.where(single & contact[i] & ~before[i], True, lock)
            new.append(jnp.where(lock, 1.0, 0.0))
            locking.append(lock & ~locked[i])
            freeing.append(~lock & locked[i])
        sw = _set_gates(sw, self.locks, new)
        # the swing knee's lock, and the trailing knee's release, in this step
        sw = set_mark(model, sw, "knee_lock", jnp.any(jnp.stack(locking)), step.obs.t)
        sw = set_mark(model, sw, "knee_release", jnp.any(jnp.stack(freeing)), step.obs.t)
        memory["knee_contact"] = contact
        return eqx.tree_at(lambda s: s.memory, sw, memory)


@dataclasses.dataclass(frozen=True)
class AnkleActuation(Strategy):
    """Ankle push-off torques (module doc). `ankles[i]`: the actuator of foot i;
    `springs[i]`: the torsional element of that ankle (its rest angle is the
    equilibrium theta_a0)."""

    ankles: tuple[int, ...]
    springs: tuple[int, ...]
    event_key = "ankle"
    after = (("PhaseBookkeeping", "the phase of this step"),)
    marks = ("push_off",)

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
        # At a footfall the trailing foot's ankle is armed (the right one at a
        # left footfall, DSLF; the left one at DSRF); in a single support (a
        # start from the state) the stance foot's.
        foot = jnp.select([sw.phase == DSLF, sw.phase == LFS, sw.phase == DSRF],
                          [1, 0, 0], 1)
        armed = jnp.arange(len(self.ankles)) == foot
        return eqx.tree_at(lambda s: s.memory, sw, {**sw.memory, "ankle_armed": armed})

    def update(self, model, opts, step, sw):
        cond = step.obs.own[self.event_key]
        na = len(self.ankles)
        armed = sw.memory["ankle_armed"]
        on = _gates(sw, self.ankles)
        ev = step.events
        new_on, new_armed, fired = [], [], []
        for i in range(len(self.ankles)):
            other = 1 - i
            arm = armed[i] | ((sw.phase == _SINGLE_OF[i]) & ev.off[other])
            fire = arm & cond[i] & cond[na + i]
            fired.append(fire)
            o = on[i] | fire
            o = jnp.where(ev.off[i], False, o)
            arm = jnp.where(fire | ev.off[i], False, arm)
            new_on.append(jnp.where(o, 1.0, 0.0))
            new_armed.append(arm)
        sw = _set_gates(sw, self.ankles, new_on)
        # a push-off with a torque (one switched off by a zero torque is none)
        torque = jnp.stack([model.actuator_torque[k] != 0 for k in self.ankles])
        sw = set_mark(model, sw, "push_off", jnp.any(jnp.stack(fired) & torque),
                      step.obs.t)
        return eqx.tree_at(lambda s: s.memory, sw,
                           {**sw.memory, "ankle_armed": jnp.stack(new_armed)})


@dataclasses.dataclass(frozen=True)
class HipActuation(Strategy):
    """Hip torques (module doc). `hips[i]`: the actuator that swings leg i forward;
    `locks[i]`: leg i's knee-lock actuator. Put it after [`KneeLock`][]."""

    hips: tuple[int, ...]
    locks: tuple[int, ...]
    after = (("PhaseBookkeeping", "the phase of this step"),
             ("KneeLock", "the knee locks"))

    def check(self, structure):
        nf, na = structure.n_feet, len(structure.actuator_pairs)
        return (index_problem("HipActuation.hips", self.hips, na, "actuators", nf)
                or index_problem("HipActuation.locks", self.locks, na, "actuators", nf))

    def initial(self, model, opts, obs, sw):
        # in a single support (a start from the state) the swing leg's hip torque
        # is on while its knee is free
        locked = _gates(sw, self.locks)
        on = [jnp.where((sw.phase == _SINGLE_OF[1 - i]) & ~locked[i], 1.0, 0.0)
              for i in range(len(self.hips))]
        return _set_gates(sw, self.hips, on)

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
