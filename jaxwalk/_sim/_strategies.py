r"""Event-based operating strategies.

A strategy is a small rule that reads the walker's state and forces after every
accepted integration step and sets discrete switches: which feet have their contact
on, which actuators are on, which phase of the gait cycle the walker is in, and
whether the rollout has an outcome (periodic, fell, ...). The force laws read the
switches through [`Gates`][jaxwalk.Gates], so the equations of motion are smooth
between steps and the switches change only between steps. Each condition a
strategy reacts to is the sign of a smooth event function of the state, and a
step in which one changes ends at its crossing, located in time
(`jaxwalk._sim._events`; `RolloutOptions.locate_events`), so a switch happens
at the time its condition changes, not at the end of the step that saw it.

The mechanism (in `jaxwalk._sim._rollout`) does the bookkeeping that every strategy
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
import enum

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .._physics._dynamics import (
    Gates,
    contact_state_traced_once,
    foot_deepest,
    foot_max,
)
from .._physics._newton import newton
from ._events import split_conditions
from ._options import STATIC_OPTIONS, TRACED_OPTIONS
from ._options import RolloutOptions as RolloutOptions

# Phases of a gait cycle (two feet: 0 = left, 1 = right).
DSLF, LFS, DSRF, RFS = 0, 1, 2, 3
PHASE_NAMES = ("DSLF", "LFS", "DSRF", "RFS")


def footfall_phase(lead) -> int:
    """The phase that starts at a footfall of foot `lead` (0 = left: DSLF, 1 =
    right: DSRF), the phase a rollout from that section starts in."""
    return DSRF if int(lead) == 1 else DSLF


def footfall_lead(phase_name: str) -> int:
    """The foot whose footfall starts phase `phase_name` (`"DSLF"`: 0, left;
    `"DSRF"`: 1, right): [`footfall_phase`][] the other way, from a result's
    `section_phase`."""
    leads = {PHASE_NAMES[footfall_phase(k)]: k for k in (0, 1)}
    if phase_name not in leads:
        raise ValueError(f"section phase {phase_name!r}: must be one of {', '.join(leads)}")
    return leads[phase_name]


class Outcome(enum.IntEnum):
    """What became of a rollout (a cell): the codes of `RolloutResult.outcome`."""

    WALKING = 0  # no outcome yet (still walking at t_max, or stopped)
    PERIODIC = 1
    FELL = 2
    TIMEOUT = 3
    DIVERGED = 4


class Reason(enum.IntEnum):
    """Why a rollout got its outcome: the codes of `RolloutResult.reason`."""

    NONE = 0
    HIP_LOW = 1  # fell: the hip below `min_hip_height` leg lengths
    GUARD_CONTACT = 2  # fell: a guard point of the walker below the ground
    PHASE_TIMEOUT = 3  # timeout: a phase lasted over `phase_timeout`
    NON_FINITE = 4  # diverged: a NaN or inf in the state
    STEP_SIZE = 5  # diverged: the step size fell below `dt_min`
    RATE_LIMIT = 6  # diverged: a generalised velocity above `max_rate`
    T_MAX = 7  # walking at `t_max`
    STEP_BUFFER_FULL = 8  # walking: `max_steps` footfalls recorded
    PERIODIC = 9  # periodic: the study's periodicity test passed
    CONTRACTING = 10  # periodic: decided early, contracting onto a gait of the map


# The codes as plain ints (what traced code compares with) and the names, both
# from the enums: a code and its name cannot drift apart.
WALKING, PERIODIC, FELL, TIMEOUT, DIVERGED = (int(o) for o in Outcome)
OUTCOME_NAMES = tuple(o.name.lower() for o in Outcome)
REASON_NAMES = tuple(r.name.lower() for r in Reason)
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
    R_CONTRACTING,
) = (int(r) for r in Reason)


# The options are a pytree: their float fields traced, the rest static.
jax.tree_util.register_dataclass(RolloutOptions, data_fields=list(TRACED_OPTIONS),
                                 meta_fields=list(STATIC_OPTIONS))


class Observation(eqx.Module):
    """What the strategies see of the walker after a step.

    - `t`, `y`: time and state.
    - `foot_force (nf,)`: total normal force on each foot (N).
    - `foot_depth (nf,)`: deepest penetration of the foot's contacts (m; < 0: clear).
    - `foot_x (nf,)`: mean slope coordinate of the foot's contact points (m).
    - `hip_height`: hip above the ground below it (m).
    - `guard_height`: lowest guard point above the ground (m; +inf if none);
      `guard_index`: which guard that is (-1 if none).
    - `finite`: state and forces finite.
    - `loaded`, `above (nf,)`: the foot-on and foot-above conditions.
    - `g`: every event function at the state, `cond`: the conditions `g > 0`
      (as located at a cut: see `jaxwalk._sim._events`), `own`: the conditions
      of each strategy with an `event_key`, by key.
    """

    t: Float[Array, ""]
    y: Float[Array, " ny"]
    foot_force: Float[Array, " nf"]
    foot_depth: Float[Array, " nf"]
    foot_x: Float[Array, " nf"]
    hip_height: Float[Array, ""]
    guard_height: Float[Array, ""]
    guard_index: Int[Array, ""]
    finite: Bool[Array, ""]
    loaded: Bool[Array, " nf"]
    above: Bool[Array, " nf"]
    g: Float[Array, " ne"]
    cond: Bool[Array, " ne"]
    own: dict

    def with_conditions(self, cond) -> Observation:
        """This observation with the conditions `cond (ne,)` (the located
        ones at a cut) and the per-foot and per-strategy views of them."""
        nf = self.foot_force.shape[0]
        sizes = {k: v.shape[0] for k, v in self.own.items()}
        loaded, above, own = split_conditions(cond, nf, sizes)
        return eqx.tree_at(lambda o: (o.cond, o.loaded, o.above, o.own), self,
                           (cond, loaded, above, own))


class Events(eqx.Module):
    """Edges of the per-foot conditions over the last step, each `(nf,)` bool."""

    on: Bool[Array, " nf"]
    off: Bool[Array, " nf"]
    above: Bool[Array, " nf"]
    loaded: Bool[Array, " nf"]


class StepInfo(eqx.Module):
    """One accepted step as the strategies see it (`gates`: those the step was
    integrated with)."""

    t0: Float[Array, ""]
    y0: Float[Array, " ny"]
    prev: Observation
    obs: Observation
    events: Events
    interpolation: eqx.Module  # the solver's dense output on [t0, t1]: .evaluate(t)
    gates: eqx.Module = None


N_PENDING = 2  # sections a cell may hold between two flushes of its record


class Switches(eqx.Module):
    """Discrete state carried through a rollout (small: it is updated every step).

    - `contact_on (nf,)`, `actuator (na,)`: gates read by the force laws;
      `actuator_from`, `actuator_t (na,)`: each actuator gate's value just before
      its last change and the time of the change (the rollout keeps them, for
      the gates' release ramps: [`Gates`][jaxwalk.Gates]).
    - `phase`, `t_phase`: current phase and the time it began.
    - `n_steps`: steps completed; `last_t`, `last_x`, `last_land_x`: time, hip x
      and landing-foot x of the latest Poincare section.
    - `recent (n_check, 3)`: (length, period, speed) of the last `n_check` steps
      (footfalls, or cycles: `RolloutOptions.per`), newest last (NaN before there
      are that many); `last_step (3,)`: those of the latest footfall.
    - `marks (nm,)`: the times (s) of the events of the current step that the
      strategies mark ([`mark_names`][]: the first of each since the step's
      footfall; NaN before it happens).
    - `pending_count`, `pending_t (P,)`, `pending_y (P, ny)`, `pending_lead (P,)`,
      `pending_stats (P, 3)`, `pending_marks (P, nm)`: sections not yet copied
      into the rollout's record (the rollout flushes them every chunk of steps).
    - `outcome`, `reason`: outcome code and reason (see `OUTCOME_NAMES`,
      `REASON_NAMES`); `detail`: what the reason names, -1 if nothing
      ([`reason_detail`][]).
    - `memory`: free for further strategies.
    """

    contact_on: Bool[Array, " nf"]
    actuator: Float[Array, " na"]
    actuator_from: Float[Array, " na"]
    actuator_t: Float[Array, " na"]
    phase: Int[Array, ""]
    t_phase: Float[Array, ""]
    n_steps: Int[Array, ""]
    last_t: Float[Array, ""]
    last_x: Float[Array, ""]
    last_land_x: Float[Array, ""]
    recent: Float[Array, "nc 3"]
    last_step: Float[Array, " 3"]
    marks: Float[Array, " nm"]
    pending_count: Int[Array, ""]
    pending_t: Float[Array, " P"]
    pending_y: Float[Array, "P ny"]
    pending_lead: Int[Array, " P"]
    pending_stats: Float[Array, "P 3"]
    pending_marks: Float[Array, "P nm"]
    outcome: Int[Array, ""]
    reason: Int[Array, ""]
    detail: Int[Array, ""]
    memory: dict


def mark_names(structure) -> tuple[str, ...]:
    """The names of the per-step event times the walker's strategies mark
    (`Strategy.marks`, in the strategies' order): the columns of
    `RolloutResult.step_marks`."""
    return tuple(m for s in structure.strategies for m in getattr(s, "marks", ()))


def set_mark(model, sw: Switches, name: str, happened, t) -> Switches:
    """`sw` with the mark `name` (one of the strategy's `marks`) set to the time
    `t` where `happened` and it is not set yet in this step."""
    k = mark_names(model.structure).index(name)
    m = sw.marks[k]
    return eqx.tree_at(lambda s: s.marks, sw,
                       sw.marks.at[k].set(jnp.where(happened & jnp.isnan(m), t, m)))


# A foot within TOUCH_DEPTH of the ground (m) and not leaving it faster than
# TOUCH_RATE (m/s) bears load at a start from the state: a rigid model's heel
# strike leaves the landing heel at depth 0 and at rest, the trailing foot
# rising.
TOUCH_DEPTH = 1e-6
TOUCH_RATE = 1e-6
START_KEY = "start_from_state"
"""The key of `Switches.memory` where a strategy's `initial` reads whether the
rollout starts from its state (a bool array; removed before the rollout
begins): see [`initial_switches`][jaxwalk._sim._strategies.initial_switches]."""


def landing_compression(model, y):
    """Per foot, the rate at which its deepest contact is being pressed into the
    ground (m/s, `(nf,)`; > 0 while compressing), from the geometry alone: the
    event function of an impact's end (it turns to zero at the largest
    compression) and of a touching foot's load at a start from the state."""
    st = model.structure
    n = st.n_q
    info = contact_state_traced_once(model, y[:n], y[n:], Gates.all_on(st))
    return foot_deepest(model, info.depth, info.depth_rate)


def bearing_feet(model, obs: Observation):
    """The feet that bear load in the state of `obs` (`(nf,)` bool): loaded
    (normal force above the threshold), or touching the ground (within
    `TOUCH_DEPTH`) and not rising out of it (its deepest contact's
    [`landing_compression`][] above `-TOUCH_RATE`)."""
    touching = ((obs.foot_depth > -TOUCH_DEPTH)
                & (landing_compression(model, obs.y) > -TOUCH_RATE))
    return obs.loaded | touching


def state_phase(bearing, foot_x, foot_depth):
    """The phase of a two-footed walker whose feet `bearing (2,)` bear load:
    both, the double support begun by the foot ahead (DSLF: the left one); one,
    its single support (LFS, RFS); none (in flight), the single support of the
    lower foot."""
    single = jnp.where(bearing[0] | (~bearing[1] & (foot_depth[0] >= foot_depth[1])),
                       LFS, RFS)
    double = jnp.where(foot_x[0] >= foot_x[1], DSLF, DSRF)
    return jnp.where(bearing[0] & bearing[1], double, single).astype(jnp.int32)


def stance_foot(phase):
    """The foot that landed last in `phase` (0 in DSLF and LFS, 1 in DSRF and
    RFS)."""
    return jnp.where((phase == DSRF) | (phase == RFS), 1, 0)


def initial_switches(model, opts: RolloutOptions, obs: Observation, phase) -> Switches:
    """The switches at the start of a rollout from the state of `obs` (seen
    with every contact on), in phase `phase` (a footfall's, DSLF or DSRF). Where
    `opts.start == "state"` (static) the phase is read from the state instead
    ([`bearing_feet`][], [`state_phase`][]) and each strategy's `initial` sees
    `obs.loaded` as the feet that bear load and `memory[START_KEY]` True, so
    that a foot bearing no load starts with its contact off (ground clearance)
    and its knee free (the knee lock)."""
    st = model.structure
    ny = obs.y.shape[0]
    from_state = opts.start == "state" and st.n_feet == 2
    if from_state:
        bearing = bearing_feet(model, obs)
        phase = state_phase(bearing, obs.foot_x, obs.foot_depth)
        obs = eqx.tree_at(lambda o: o.loaded, obs, bearing)
    sw = Switches(
        contact_on=jnp.ones(st.n_feet, dtype=bool),
        actuator=jnp.zeros(len(st.actuator_pairs)),
        actuator_from=jnp.zeros(len(st.actuator_pairs)),
        actuator_t=jnp.full(len(st.actuator_pairs), obs.t),
        phase=jnp.asarray(phase, dtype=jnp.int32),
        t_phase=obs.t,
        n_steps=jnp.asarray(0, dtype=jnp.int32),
        last_t=obs.t,
        last_x=obs.y[0],
        last_land_x=obs.foot_x[stance_foot(phase)],
        recent=jnp.full((opts.n_check, 3), jnp.nan),
        last_step=jnp.full((3,), jnp.nan),
        marks=jnp.full((len(mark_names(st)),), jnp.nan),
        pending_count=jnp.asarray(0, dtype=jnp.int32),
        pending_t=jnp.full((N_PENDING,), jnp.nan),
        pending_y=jnp.full((N_PENDING, ny), jnp.nan),
        pending_lead=jnp.full((N_PENDING,), -1, dtype=jnp.int32),
        pending_stats=jnp.full((N_PENDING, 3), jnp.nan),
        pending_marks=jnp.full((N_PENDING, len(mark_names(st))), jnp.nan),
        outcome=jnp.asarray(WALKING, dtype=jnp.int32),
        reason=jnp.asarray(R_NONE, dtype=jnp.int32),
        detail=jnp.asarray(-1, dtype=jnp.int32),
        memory={k: v for s in st.strategies for k, v in s.init_memory(model).items()},
    )
    sw = eqx.tree_at(lambda s: s.memory, sw,
                     {**sw.memory, START_KEY: jnp.asarray(from_state)})
    for s in st.strategies:
        sw = s.initial(model, opts, obs, sw)
    memory = {k: v for k, v in sw.memory.items() if k != START_KEY}
    return eqx.tree_at(lambda s: (s.actuator_from, s.memory), sw, (sw.actuator, memory))


def gate_changes(model, before: Switches, after: Switches, t) -> Switches:
    """`after` (the switches a strategy made from `before` at time `t`) with the
    value each changed actuator gate had in effect just before `t` and the time
    `t` recorded, where its release ramp starts from."""
    changed = after.actuator != before.actuator
    was = gates_of(before).at(model, t).actuator
    return eqx.tree_at(lambda s: (s.actuator_from, s.actuator_t), after,
                       (jnp.where(changed, was, after.actuator_from),
                        jnp.where(changed, t, after.actuator_t)))


def gates_of(sw: Switches) -> Gates:
    """The [`Gates`][jaxwalk.Gates] the switches set (with the actuators' release
    ramps)."""
    return Gates(contact=sw.contact_on.astype(float), actuator=sw.actuator,
                 actuator_from=sw.actuator_from, actuator_t=sw.actuator_t)


def fire_events(prev: Observation, obs: Observation) -> Events:
    """Events of the step from `prev` to `obs` (conditions turning true)."""
    return Events(
        on=obs.loaded & ~prev.loaded,
        off=~obs.loaded & prev.loaded,
        above=obs.above & ~prev.above,
        loaded=obs.loaded,
    )


def _decide(sw: Switches, cond, outcome, reason, detail=-1) -> Switches:
    """Set the outcome (and the reason, and what it names: `detail`) where
    `cond` holds and none is set yet."""
    new = cond & (sw.outcome == WALKING)
    return eqx.tree_at(
        lambda s: (s.outcome, s.reason, s.detail),
        sw,
        (jnp.where(new, outcome, sw.outcome), jnp.where(new, reason, sw.reason),
         jnp.where(new, jnp.asarray(detail, dtype=jnp.int32), sw.detail)),
    )


def reason_detail(structure, reason: int, detail: int) -> str:
    """What a fall's or divergence's `detail` names, in words ("" if nothing):
    the guard that touched the ground (guard_contact), the phase that lasted too
    long (phase_timeout), the coordinate too fast (rate_limit)."""
    detail = int(detail)
    if detail < 0:
        return ""
    if reason == R_GUARD and detail < len(structure.guard_names):
        return f"the {structure.guard_names[detail]} touched the ground"
    if reason == R_PHASE_TIMEOUT and detail < len(PHASE_NAMES):
        return f"in {PHASE_NAMES[detail]}"
    if reason == R_RATE:
        names = ["hip x", "hip y",
                 *(f"{b.replace('_', ' ')} angle" for b in structure.body_names)]
        if detail < len(names):
            return f"the {names[detail]}'s rate"
    return ""


class Strategy:
    """Base of the event strategies: `update(model, opts, step, sw) -> sw`.

    `smooth_switching = True` declares that the strategy changes gates only where
    the forces they control are zero (as ground clearance does), so the solver may
    keep its last stage; otherwise a change of gates makes the solver re-evaluate
    the vector field at the start of the next step. `changes_gates = False`
    declares that it never touches the gates at all (phases, failure, periodicity);
    a walker whose strategies all switch smoothly or not at all compiles without
    the re-evaluation.

    `update` runs after every integration step. A rejected step is passed as a
    null step (`obs` equal to `prev`, no events), on which a strategy must leave
    the switches as they are; this keeps the rollout from selecting between whole
    copies of the switches on every step. Where events are located
    (`RolloutOptions.locate_events`), a step ends at the earliest crossing of an
    event function in it, so a strategy acts at the time its condition changes.
    """

    smooth_switching = False
    changes_gates = True
    # The strategies this one reads the switches of, by class name: each must
    # come before it in the walker's strategies (they run in order, each seeing
    # what the ones before it set), with what it reads, for the message;
    # checked on a walker of the user's own ([`order_problem`][]).
    after: tuple[tuple[str, str], ...] = ()
    # The per-step event times this strategy marks ([`set_mark`][]), by name:
    # recorded at each footfall for the step it ends (`RolloutResult.step_marks`).
    marks: tuple[str, ...] = ()
    # A strategy with conditions of its own names them here; its `event_values`
    # are then located in time like the feet's (`jaxwalk._sim._events`) and its
    # conditions are read in `update` as `step.obs.own[event_key]`.
    event_key: str | None = None

    def event_values(self, model, opts: RolloutOptions, y):
        """The strategy's event functions at the state `y`, shape `(k,)`: smooth
        quantities whose signs are its conditions (condition = value > 0)."""
        return jnp.zeros(0)

    def event_active(self, model, sw: Switches):
        """Which of its conditions are located in time when they change, `(k,)`
        bool, from the switches at the start of the step; None (the default):
        all of them."""
        return None

    def check(self, structure) -> str:
        """What is wrong with this strategy on a walker of `structure` ("" if
        nothing): elements it names by index that the walker does not have. Run
        on a walker of the user's own before anything compiles."""
        return ""

    def init_memory(self, model) -> dict:
        """Entries this strategy keeps in `Switches.memory` (initial values)."""
        return {}

    def initial(self, model, opts: RolloutOptions, obs: Observation, sw: Switches):
        """The switches at the start of a rollout (after every strategy's
        `init_memory`, and the `initial` of the strategies before this one; `obs`
        is the initial state seen with all contacts on). At a footfall (the
        default) `sw.phase` is DSLF or DSRF; where the rollout starts from its
        state (`sw.memory[START_KEY]` True) `sw.phase` is the state's and
        `obs.loaded` the feet that bear load ([`initial_switches`][])."""
        return sw

    def update(self, model, opts: RolloutOptions, step: StepInfo, sw: Switches):
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class GroundClearance(Strategy):
    """A foot's contact goes off at its foot-off event and back on at its
    foot-above event, so that a swinging foot does not scuff the ground.

    Both switches happen where the foot's force is zero (at most
    `force_threshold`), so they do not make the force law jump."""

    smooth_switching = True

    def initial(self, model, opts, obs, sw):
        # from the state: a foot that bears no load starts clear, its contact off
        on = jnp.where(sw.memory[START_KEY], obs.loaded, sw.contact_on)
        return eqx.tree_at(lambda s: s.contact_on, sw, on)

    def update(self, model, opts, step, sw):
        ev = step.events
        on = jnp.where(ev.off, False, sw.contact_on)
        on = jnp.where(ev.above, True, on)
        return eqx.tree_at(lambda s: s.contact_on, sw, on)


def _depth_root(model, step, lead, t_lin):
    """The time in the step where the landing foot's depth on the solver's dense
    output is 0: Newton's method ([`newton`][jaxwalk._physics._newton.newton])
    from the linear estimate `t_lin` (the depth's time derivative by forward-mode
    autodiff), kept inside the step; where the depth does not increase the
    iterate stays.
    Derivatives of the result with respect to the state are those of the root
    (the implicit function), to the convergence of the iteration."""
    n = model.structure.n_q

    def depth(t):
        y = step.interpolation.evaluate(t)
        info = contact_state_traced_once(model, y[:n], y[n:], step.gates)
        return foot_max(model, info.depth)[lead]

    def linearize(t):
        d, dd = jax.jvp(depth, (t[0],), (jnp.ones_like(t[0]),))
        rising = dd > 0
        return (jnp.where(rising, d, 0.0)[None], jnp.where(rising, dd, 1.0)[None, None],
                None)

    root = newton(linearize, jnp.reshape(t_lin, (1, 1)), tol=1e-13, step_tol=1e-13,
                  max_steps=8, lower=step.t0, upper=step.obs.t)
    return root.y[0, 0]


@dataclasses.dataclass(frozen=True)
class PhaseBookkeeping(Strategy):
    """Phases DSLF -> LFS -> DSRF -> RFS -> DSLF for a two-footed walker.

    DSLF ends at the right foot-off, LFS at the right foot-on (a new double support
    and a Poincare section), DSRF at the left foot-off, RFS at the left foot-on. At
    each section the step's period, length (from the previous footfall to this one:
    where the landing foot's contact points are at touchdown) and average speed (hip
    displacement over the period) are recorded. For round feet the footfall
    distance includes the rolling of the stance foot, so in a periodic gait
    speed = length / period for every foot shape. Where events are located in
    time (`RolloutOptions.locate_events`, the default) the section is the
    landing foot's foot-on, located there; otherwise the crossing of the landing
    foot's depth is located inside the step by linear interpolation of the depth
    (or by Newton's method on it, `exact_sections`), and the section state taken
    from the solver's dense output. Sections go to the pending
    slots of the switches; the rollout copies them into its record. With
    `opts.per == "cycle"` the ring of recent steps gets, at each footfall, the
    cycle of the last two footfalls (lengths and periods summed, speed the hip's
    displacement over both periods). It marks `foot_off`: the time the
    trailing foot leaves the ground (the double support's end) in each step.
    """

    changes_gates = False
    marks = ("foot_off",)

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
        if opts.locate_events:
            # the step ends at the foot-on, located in time: the section is there
            # (the landing foot's force at its threshold; with a smoothed contact
            # law that can come a few 1e-8 m before the depth's zero)
            t_s, frac = step.obs.t, jnp.asarray(1.0)
            y_s = step.obs.y
        else:
            if opts.exact_sections:
                t_s = _depth_root(model, step, lead, t_s)
                frac = (t_s - step.t0) / jnp.maximum(step.obs.t - step.t0, 1e-300)
            y_s = step.interpolation.evaluate(t_s)
        x_feet = step.prev.foot_x + frac * (step.obs.foot_x - step.prev.foot_x)
        period = t_s - sw.last_t
        speed = (y_s[0] - sw.last_x) / period
        length = x_feet[lead] - sw.last_land_x
        stats = jnp.stack([length, period, speed])
        tested = stats if opts.per == "footfall" else cycle_stats(sw.last_step, stats)

        # The step's marks go with its section; the next step's start empty
        # (the strategies after this one mark what happens from here on).
        sw = set_mark(model, sw, "foot_off", to_lfs | to_rfs, step.obs.t)
        marks = sw.marks
        # Small writes only: the pending slot and the ring of recent steps.
        slot = (jnp.arange(N_PENDING) == sw.pending_count) & section
        recent = jnp.where(
            section, jnp.concatenate([sw.recent[1:], tested[None]], 0), sw.recent
        )
        return eqx.tree_at(
            lambda s: (
                s.phase, s.t_phase, s.n_steps, s.last_t, s.last_x, s.last_land_x,
                s.recent, s.last_step,
                s.pending_count, s.pending_t, s.pending_y, s.pending_lead,
                s.pending_stats, s.marks, s.pending_marks,
            ),
            sw,
            (
                new_phase,
                jnp.where(changed, jnp.where(section, t_s, step.obs.t), sw.t_phase),
                sw.n_steps + section.astype(jnp.int32),
                jnp.where(section, t_s, sw.last_t),
                jnp.where(section, y_s[0], sw.last_x),
                jnp.where(section, x_feet[lead], sw.last_land_x),
                recent,
                jnp.where(section, stats, sw.last_step),
                sw.pending_count + section.astype(jnp.int32),
                jnp.where(slot, t_s, sw.pending_t),
                jnp.where(slot[:, None], y_s[None, :], sw.pending_y),
                jnp.where(slot, lead, sw.pending_lead),
                jnp.where(slot[:, None], stats[None, :], sw.pending_stats),
                jnp.where(section, jnp.nan, marks),
                jnp.where(slot[:, None], marks[None, :], sw.pending_marks),
            ),
        )


@dataclasses.dataclass(frozen=True)
class FailureDetection(Strategy):
    """Fell: hip below `min_hip_height` leg lengths, or a guard point below the
    ground. Timeout: a phase lasting over `phase_timeout`. Diverged: a non-finite
    state or a generalised velocity above `max_rate`. The guard, the phase or the
    coordinate is kept as the reason's detail ([`reason_detail`][])."""

    changes_gates = False
    after = (("PhaseBookkeeping", "the start of the phase"),)

    def update(self, model, opts, step, sw):
        obs = step.obs
        n_q = model.structure.n_q
        sw = _decide(sw, ~obs.finite, DIVERGED, R_NON_FINITE)
        rates = jnp.abs(jnp.where(obs.finite, obs.y[n_q:], 0.0))
        sw = _decide(sw, jnp.max(rates) > opts.max_rate, DIVERGED, R_RATE,
                     jnp.argmax(rates))
        sw = _decide(
            sw, obs.hip_height < opts.min_hip_height * model.ref_length, FELL, R_HIP_LOW
        )
        sw = _decide(sw, obs.guard_height < 0, FELL, R_GUARD, obs.guard_index)
        sw = _decide(sw, obs.t - sw.t_phase > opts.phase_timeout, TIMEOUT, R_PHASE_TIMEOUT,
                     sw.phase)
        return sw


def cycle_stats(first, second):
    """(length, period, speed) of a gait cycle from those of its two footfalls
    (each `(..., 3)`): lengths and periods add, the speed is the hip's
    displacement over the two periods."""
    length = first[..., 0] + second[..., 0]
    period = first[..., 1] + second[..., 1]
    speed = (first[..., 2] * first[..., 1] + second[..., 2] * second[..., 1]) / period
    return jnp.stack([length, period, speed], -1)


def periodicity_test(recent, n_check: int, eps: float):
    """Std of the average speeds of the last `n_check` steps (`recent[:, 2]`)
    below `eps`; False while fewer steps are known (NaN)."""
    v = recent[:, 2]
    ok = jnp.all(jnp.isfinite(v))
    return ok & (jnp.std(jnp.where(ok, v, 0.0)) < eps)


@dataclasses.dataclass(frozen=True)
class Periodicity(Strategy):
    """After each new step: periodic when the last N_c average speeds have a
    standard deviation below eps_c (only ends the rollout if `stop_when_periodic`)."""

    changes_gates = False
    after = (("PhaseBookkeeping", "the steps' speeds"),)

    def update(self, model, opts, step, sw):
        ok = periodicity_test(sw.recent, opts.n_check, opts.eps_check)
        if not opts.stop_when_periodic:
            return sw
        return _decide(sw, ok, PERIODIC, R_PERIODIC)


def order_problem(strategies) -> str:
    """"" if every strategy of `strategies` (in the order they run) comes after
    the ones it reads ([`Strategy.after`][]); else what is wrong, in one line."""
    names = [type(s).__name__ for s in strategies]
    kinds = [{c.__name__ for c in type(s).__mro__} for s in strategies]  # subclasses too
    for i, s in enumerate(strategies):
        for need, reads in getattr(s, "after", ()):
            at = [j for j, k in enumerate(kinds) if need in k]
            if not at or at[0] > i:
                where = ("is missing" if not at
                         else f"is strategy {at[0]} and {names[i]} strategy {i}")
                return (f"strategy {names[i]} reads {reads} that {need} sets, so {need} "
                        f"must come before it; {need} {where} (strategies run in the "
                        "order given)")
    return ""


def index_problem(what: str, idx, count: int, kind: str, n_feet: int) -> str:
    """"" if `idx` holds one index per foot, each below `count` (the walker's
    number of `kind`); else what is wrong, for [`Strategy.check`][]."""
    idx = tuple(idx)
    if len(idx) != n_feet:
        return f"{what} names {len(idx)} {kind}, one per foot is needed ({n_feet})"
    bad = [i for i in idx if not isinstance(i, int) or not 0 <= i < count]
    if bad:
        has = f"{count} (0..{count - 1})" if count else "none"
        return f"{what} names {kind} {bad[0]!r}; the walker has {has}"
    return ""


def default_strategies(ground_clearance: bool = True):
    """The strategies of a passive walker: ground clearance (optional), phases,
    failure detection, periodicity."""
    first = (GroundClearance(),) if ground_clearance else ()
    return first + (PhaseBookkeeping(), FailureDetection(), Periodicity())
