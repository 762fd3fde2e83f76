r"""Event-based operating strategies.

A strategy is a small rule that reads the walker's state and forces after every
accepted integration step and sets discrete switches: which feet have their contact
on, which actuators are on, which phase of the gait cycle the walker is in, and
whether the rollout has an outcome (periodic, fell, ...). The force laws read the
switches through [`Gates`][jaxwalk.Gates], so the equations of motion are smooth
between steps and the switches change only between steps.

The mechanism (in `jaxwalk._rollout`) does the bookkeeping that every strategy
shares: it computes an [`Observation`][] after each accepted step, compares it with
the previous one to fire [`Events`][] (a condition turning from false to true), and
calls each strategy of the walker in order:

    switches = strategy.update(model, options, step, switches)

Strategies are frozen dataclasses (static, hashable); everything they remember lives
in [`Switches`][] (their `memory` dict is free for walker-specific strategies).

Events (per foot, after the study):

| event | condition |
|---|---|
| foot-on | the foot's normal force exceeds `force_threshold` |
| foot-off | the foot's normal force falls to `force_threshold` or below |
| foot-above | every contact of the foot is above the ground and the foot is ahead of every other foot (it has swung past) |
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

# Phases of a gait cycle (two feet: 0 = left, 1 = right).
DSLF, LFS, DSRF, RFS = 0, 1, 2, 3
PHASE_NAMES = ("DSLF", "LFS", "DSRF", "RFS")

# Outcome codes.
WALKING, PERIODIC, FELL, TIMEOUT, DIVERGED = 0, 1, 2, 3, 4
OUTCOME_NAMES = ("walking", "periodic", "fell", "timeout", "diverged")

# Reasons behind an outcome.
REASON_NAMES = (
    "none",
    "hip_low",
    "guard_contact",
    "phase_timeout",
    "non_finite",
    "step_size",
    "rate_limit",
    "t_max",
    "step_buffer_full",
    "periodic",
)
(
    R_NONE,
    R_HIP_LOW,
    R_GUARD,
    R_PHASE_TIMEOUT,
    R_NON_FINITE,
    R_STEP_SIZE,
    R_RATE,
    R_T_MAX,
    R_BUFFER,
    R_PERIODIC,
) = range(len(REASON_NAMES))


@dataclasses.dataclass(frozen=True)
class RolloutOptions:
    """Static options of a rollout (changing one recompiles).

    **Integration.** `solver`: "dopri5" | "tsit5" | "bosh3" (diffrax explicit RK);
    `rtol`, `atol`: error tolerances of the PID step-size controller; `dt_max`:
    largest step (s); `dt0`: first step (s); `dt_min`: a step below this means the
    rollout diverged; `t_max`: simulated time budget (s).

    **Events.** `force_threshold`: a foot is loaded when its normal force exceeds
    this (N); `phase_timeout`: a phase longer than this (s) ends the rollout as
    `timeout`; `min_hip_height`: fall when the hip is lower than this fraction of the
    leg length above the ground; `max_rate`: any generalised velocity above this
    (m/s or rad/s) means the rollout diverged.

    **Periodicity.** `n_check` (N_c) steps whose average speeds have a standard
    deviation below `eps_check` (eps_c, m/s) make the gait periodic;
    `stop_when_periodic` ends the rollout there; `max_steps` sizes the per-step
    record (the rollout ends as `walking` when it is full).

    **Saving.** `n_save` samples of the trajectory every `save_dt` seconds (0 = none).
    """

    solver: str = "dopri5"
    rtol: float = 1e-5
    atol: float = 1e-5
    dt_max: float = 1e-4
    dt0: float = 1e-5
    dt_min: float = 1e-10
    t_max: float = 20.0
    force_threshold: float = 1e-6
    phase_timeout: float = 2.0
    min_hip_height: float = 0.5
    max_rate: float = 1e3
    n_check: int = 5
    eps_check: float = 5e-5
    stop_when_periodic: bool = True
    max_steps: int = 64
    n_save: int = 0
    save_dt: float = 0.01


class Observation(eqx.Module):
    """What the strategies see of the walker after a step.

    - `t`, `y`: time and state.
    - `foot_force (nf,)`: total normal force on each foot (N).
    - `foot_depth (nf,)`: deepest penetration of the foot's contacts (m; < 0: clear).
    - `foot_x (nf,)`: mean slope coordinate of the foot's contact points (m).
    - `hip_height`: hip above the ground below it (m).
    - `guard_height`: lowest guard point above the ground (m; +inf if none).
    - `finite`: state and forces finite.
    """

    t: Float[Array, ""]
    y: Float[Array, " ny"]
    foot_force: Float[Array, " nf"]
    foot_depth: Float[Array, " nf"]
    foot_x: Float[Array, " nf"]
    hip_height: Float[Array, ""]
    guard_height: Float[Array, ""]
    finite: Bool[Array, ""]


class Events(eqx.Module):
    """Edges of the per-foot conditions over the last step, each `(nf,)` bool."""

    on: Bool[Array, " nf"]
    off: Bool[Array, " nf"]
    above: Bool[Array, " nf"]
    loaded: Bool[Array, " nf"]


class StepInfo(eqx.Module):
    """One accepted step as the strategies see it."""

    t0: Float[Array, ""]
    y0: Float[Array, " ny"]
    prev: Observation
    obs: Observation
    events: Events
    interpolation: eqx.Module  # the solver's dense output on [t0, t1]: .evaluate(t)


class Switches(eqx.Module):
    """Discrete state carried through a rollout.

    `S = max_steps + 1` sections (index 0 is the initial state).

    - `contact_on (nf,)`, `actuator (na,)`: gates read by the force laws.
    - `phase`, `t_phase`: current phase and the time it began.
    - `n_steps`: steps completed; `section_t (S,)`, `section_x (S,)` (hip x),
      `section_y (S, ny)`, `section_lead (S,)` (foot that landed): the state at the
      start of each double support, located within the step by interpolation.
    - `step_length`, `step_period`, `step_speed (S,)`: statistics of step k (from
      section k-1 to k; index 0 unused, NaN).
    - `outcome`, `reason`: outcome code and reason (see `OUTCOME_NAMES`,
      `REASON_NAMES`).
    - `memory`: free for further strategies.
    """

    contact_on: Bool[Array, " nf"]
    actuator: Float[Array, " na"]
    phase: Int[Array, ""]
    t_phase: Float[Array, ""]
    n_steps: Int[Array, ""]
    section_t: Float[Array, " S"]
    section_x: Float[Array, " S"]
    section_y: Float[Array, "S ny"]
    section_lead: Int[Array, " S"]
    step_length: Float[Array, " S"]
    step_period: Float[Array, " S"]
    step_speed: Float[Array, " S"]
    outcome: Int[Array, ""]
    reason: Int[Array, ""]
    memory: dict


def initial_switches(model, opts: RolloutOptions, obs: Observation, phase) -> Switches:
    st = model.structure
    s = opts.max_steps + 1
    nan = jnp.full((s,), jnp.nan)
    return Switches(
        contact_on=jnp.ones(st.n_feet, dtype=bool),
        actuator=jnp.zeros(len(st.actuator_pairs)),
        phase=jnp.asarray(phase, dtype=jnp.int32),
        t_phase=obs.t,
        n_steps=jnp.asarray(0, dtype=jnp.int32),
        section_t=nan.at[0].set(obs.t),
        section_x=nan.at[0].set(obs.y[0]),
        section_y=jnp.full((s, obs.y.shape[0]), jnp.nan).at[0].set(obs.y),
        section_lead=jnp.full((s,), -1, dtype=jnp.int32).at[0].set(
            jnp.where(phase == DSRF, 1, 0)
        ),
        step_length=nan,
        step_period=nan,
        step_speed=nan,
        outcome=jnp.asarray(WALKING, dtype=jnp.int32),
        reason=jnp.asarray(R_NONE, dtype=jnp.int32),
        memory={},
    )


def conditions(obs: Observation, opts: RolloutOptions):
    """Per-foot (loaded, above) conditions of an observation."""
    loaded = obs.foot_force > opts.force_threshold
    nf = obs.foot_x.shape[0]
    if nf > 1:
        others = jnp.stack(
            [jnp.max(jnp.delete(obs.foot_x, i, assume_unique_indices=True)) for i in range(nf)]
        )
        ahead = obs.foot_x > others
    else:
        ahead = jnp.ones(1, dtype=bool)
    above = (obs.foot_depth < 0) & ahead
    return loaded, above


def fire_events(prev: Observation, obs: Observation, opts: RolloutOptions) -> Events:
    l0, a0 = conditions(prev, opts)
    l1, a1 = conditions(obs, opts)
    return Events(on=l1 & ~l0, off=~l1 & l0, above=a1 & ~a0, loaded=l1)


def _decide(sw: Switches, cond, outcome, reason) -> Switches:
    """Set the outcome where `cond` holds and none is set yet."""
    new = cond & (sw.outcome == WALKING)
    return eqx.tree_at(
        lambda s: (s.outcome, s.reason),
        sw,
        (jnp.where(new, outcome, sw.outcome), jnp.where(new, reason, sw.reason)),
    )


class Strategy:
    """Base of the event strategies: `update(model, opts, step, sw) -> sw`."""

    def update(self, model, opts: RolloutOptions, step: StepInfo, sw: Switches):
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class GroundClearance(Strategy):
    """A foot's contact goes off at its foot-off event and back on at its
    foot-above event, so that a swinging foot does not scuff the ground."""

    def update(self, model, opts, step, sw):
        ev = step.events
        on = jnp.where(ev.off, False, sw.contact_on)
        on = jnp.where(ev.above, True, on)
        return eqx.tree_at(lambda s: s.contact_on, sw, on)


@dataclasses.dataclass(frozen=True)
class PhaseBookkeeping(Strategy):
    """Phases DSLF -> LFS -> DSRF -> RFS -> DSLF for a two-footed walker.

    DSLF ends at the right foot-off, LFS at the right foot-on (a new double support
    and a Poincare section), DSRF at the left foot-off, RFS at the left foot-on. At
    each section the step's period, length (landing foot minus the other foot) and
    average speed (hip displacement over the period) are recorded. The crossing is
    located inside the step by linear interpolation of the landing foot's depth,
    and the section state by the solver's dense output.
    """

    def update(self, model, opts, step, sw):
        ev = step.events
        ph = sw.phase
        left_off, right_off = ev.off[0], ev.off[1]
        left_on, right_on = ev.on[0], ev.on[1]
        to_lfs = (ph == DSLF) & right_off
        to_dsrf = (ph == LFS) & right_on
        to_rfs = (ph == DSRF) & left_off
        to_dslf = (ph == RFS) & left_on
        new_phase = jnp.select(
            [to_lfs, to_dsrf, to_rfs, to_dslf], [LFS, DSRF, RFS, DSLF], ph
        ).astype(jnp.int32)
        changed = new_phase != ph
        section = to_dsrf | to_dslf
        lead = jnp.where(to_dsrf, 1, 0)

        # Crossing time from the landing foot's depth: d0 <= 0 < d1.
        d0 = step.prev.foot_depth[lead]
        d1 = step.obs.foot_depth[lead]
        denom = jnp.where(d1 - d0 > 0, d1 - d0, 1.0)
        frac = jnp.clip(jnp.where(d1 - d0 > 0, -d0 / denom, 1.0), 0.0, 1.0)
        t_s = step.t0 + frac * (step.obs.t - step.t0)
        y_s = step.interpolation.evaluate(t_s)
        x_feet = step.prev.foot_x + frac * (step.obs.foot_x - step.prev.foot_x)

        # The rollout stops once the record is full; clamp to stay in bounds.
        kk = jnp.minimum(sw.n_steps + 1, opts.max_steps)
        period = t_s - sw.section_t[kk - 1]
        speed = (y_s[0] - sw.section_x[kk - 1]) / period
        length = x_feet[lead] - x_feet[1 - lead]

        def put(arr, val):
            return jnp.where(section, arr.at[kk].set(val), arr)

        sw = eqx.tree_at(
            lambda s: (
                s.phase, s.t_phase, s.n_steps, s.section_t, s.section_x, s.section_y,
                s.section_lead, s.step_length, s.step_period, s.step_speed,
            ),
            sw,
            (
                new_phase,
                jnp.where(changed, jnp.where(section, t_s, step.obs.t), sw.t_phase),
                jnp.where(section, kk, sw.n_steps).astype(jnp.int32),
                put(sw.section_t, t_s),
                put(sw.section_x, y_s[0]),
                jnp.where(section, sw.section_y.at[kk].set(y_s), sw.section_y),
                put(sw.section_lead, lead),
                put(sw.step_length, length),
                put(sw.step_period, period),
                put(sw.step_speed, speed),
            ),
        )
        return sw


@dataclasses.dataclass(frozen=True)
class FailureDetection(Strategy):
    """Fell: hip below `min_hip_height` leg lengths, or a guard point below the
    ground. Timeout: a phase lasting over `phase_timeout`. Diverged: a non-finite
    state or a generalised velocity above `max_rate`."""

    def update(self, model, opts, step, sw):
        obs = step.obs
        n_q = model.structure.n_q
        sw = _decide(sw, ~obs.finite, DIVERGED, R_NON_FINITE)
        rate = jnp.max(jnp.abs(jnp.where(obs.finite, obs.y[n_q:], 0.0)))
        sw = _decide(sw, rate > opts.max_rate, DIVERGED, R_RATE)
        sw = _decide(
            sw, obs.hip_height < opts.min_hip_height * model.ref_length, FELL, R_HIP_LOW
        )
        sw = _decide(sw, obs.guard_height < 0, FELL, R_GUARD)
        sw = _decide(sw, obs.t - sw.t_phase > opts.phase_timeout, TIMEOUT, R_PHASE_TIMEOUT)
        return sw


def periodicity_test(step_speed, n_steps, n_check: int, eps: float):
    """Std of the average speed of the last `n_check` steps below `eps`."""
    start = jnp.maximum(n_steps - n_check + 1, 1)
    last = jax.lax.dynamic_slice(step_speed, (start,), (n_check,))
    enough = n_steps >= n_check
    last = jnp.where(enough, last, 0.0)
    return enough & jnp.all(jnp.isfinite(last)) & (jnp.std(last) < eps)


@dataclasses.dataclass(frozen=True)
class Periodicity(Strategy):
    """After each new step: periodic when the last N_c average speeds have a
    standard deviation below eps_c (only ends the rollout if `stop_when_periodic`)."""

    def update(self, model, opts, step, sw):
        ok = periodicity_test(sw.step_speed, sw.n_steps, opts.n_check, opts.eps_check)
        if not opts.stop_when_periodic:
            return sw
        return _decide(sw, ok, PERIODIC, R_PERIODIC)


def default_strategies():
    return (GroundClearance(), PhaseBookkeeping(), FailureDetection(), Periodicity())


def gait_summary(step_length, step_period, step_speed, n_steps, n_check: int):
    """Mean length, period and speed over the last `n_check` steps."""
    start = jnp.maximum(n_steps - n_check + 1, 1)
    out = []
    for arr in (step_length, step_period, step_speed):
        out.append(jnp.mean(jax.lax.dynamic_slice(arr, (start,), (n_check,))))
    return out

