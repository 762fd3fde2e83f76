"""Rollouts: a diffrax solver and step-size controller driven step by step inside a
`lax.while_loop`, with the event strategies updated after every accepted step.

`rollout` is a pure function of (model, initial state); `jax.vmap` it over initial
states and/or models (parameters) to run thousands of cells in one program. One
cell never raises: it ends with an outcome code.

The loop is two-level. The inner loop ([`advance`][]) takes up to `opts.chunk`
integration steps and carries only small state (the ODE state, solver and
controller state, the [`Switches`][jaxwalk._sim._strategies.Switches]); sections found
meanwhile wait in the switches' pending slots. Between chunks the pending sections
are copied into the per-step record, so the large record arrays are touched once a
chunk, not once a step. `init_state` / `advance` / `finalize` are public so that a
batch driver can run chunks and retire finished cells between them.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .._physics._dynamics import (
    Gates,
    contact_state_traced_once,
    foot_max,
    foot_sums,
    guard_points,
    vector_field_traced_once,
)
from .._physics._model import Model
from ._events import (
    event_floors,
    foot_event_values,
    held_loaded,
    locate,
    split_conditions,
)
from ._programs import cached_jit
from ._solvers import StageLoop, Unrolled
from ._strategies import (
    DIVERGED,
    DSLF,
    N_PENDING,
    PERIODIC,
    R_BUFFER,
    R_PERIODIC,
    R_STEP_SIZE,
    R_T_MAX,
    WALKING,
    Observation,
    RolloutOptions,
    StepInfo,
    Switches,
    _decide,
    fire_events,
    gate_changes,
    gates_of,
    initial_switches,
    periodicity_test,
    stance_foot,
)

SOLVERS = {
    "dopri5": diffrax.Dopri5,
    "tsit5": diffrax.Tsit5,
    "bosh3": diffrax.Bosh3,
}


class Trajectory(eqx.Module):
    """Samples of a rollout every `save_dt` (unused rows are NaN / -1).

    - `t (n_save,)`, `y (n_save, ny)`: time and state;
    - `phase (n_save,)`, `contact_on (n_save, nf)`, `actuator (n_save, na)`: switches
      in force (after the strategies of the step that reached the sample).
    - `energy (n_save, ns)`: cumulative energy by source when the model has the
      energy accounting strategy (ns = 0 otherwise).
    - `count`: number of rows filled.
    """

    t: Float[Array, " n"]
    y: Float[Array, "n ny"]
    phase: Int[Array, " n"]
    contact_on: Bool[Array, "n nf"]
    actuator: Float[Array, "n na"]
    energy: Float[Array, "n ns"]
    count: Int[Array, ""]


class RolloutResult(eqx.Module):
    """Outcome of one rollout (batch dimensions in front under `vmap`).

    - `outcome`, `reason`: codes ([`Outcome`][jaxwalk.Outcome], [`Reason`][jaxwalk.Reason];
      their names `jaxwalk.OUTCOME_NAMES`, `jaxwalk.REASON_NAMES`);
      `reason_detail`: what the reason names (the guard's index for
      guard_contact, the phase for phase_timeout, the coordinate for
      rate_limit; -1 otherwise), in words by `jaxwalk.reason_detail`.
    - `t_end`, `y_end`: where it stopped.
    - `n_steps`: steps completed; `step_length`, `step_period`, `step_speed` (S,):
      per-step statistics (index k = step k, index 0 NaN).
    - `section_t (S,)`, `section_y (S, ny)`, `section_lead (S,)`: the state at each
      Poincare section (start of each double support; 0 = left foot landed).
    - `step_marks (S, nm)`: the times (s, absolute) of the events the strategies
      mark in each step (row k: step k, from section k - 1 to section k; row 0
      NaN), the first of each in the step, NaN where it did not happen; the
      columns are `jaxwalk.mark_names(model.structure)` (e.g. `foot_off`: the
      trailing foot leaving the ground; the kneed walker's `knee_lock`,
      `knee_release`, `push_off`). A switch that a strategy turns on as the
      rollout starts (the trailing ankle's push-off, armed and already
      compressed at a footfall) is marked at the start.
    - `gait_length`, `gait_period`, `gait_speed`: means over the last N_c steps when
      periodic, else NaN.
    - `n_accepted`, `n_rejected`: integration steps (rejected: by the step-size
      controller, or cut at a located event and redone to it).
    - `trajectory`: a [`Trajectory`][] (empty when `n_save == 0`).
    - `memory`: what the strategies keep (e.g. the energy accounting's totals).
    """

    outcome: Int[Array, ""]
    reason: Int[Array, ""]
    reason_detail: Int[Array, ""]
    t_end: Float[Array, ""]
    y_end: Float[Array, " ny"]
    n_steps: Int[Array, ""]
    step_length: Float[Array, " S"]
    step_period: Float[Array, " S"]
    step_speed: Float[Array, " S"]
    section_t: Float[Array, " S"]
    section_y: Float[Array, "S ny"]
    section_lead: Int[Array, " S"]
    step_marks: Float[Array, "S nm"]
    gait_length: Float[Array, ""]
    gait_period: Float[Array, ""]
    gait_speed: Float[Array, ""]
    n_accepted: Int[Array, ""]
    n_rejected: Int[Array, ""]
    trajectory: Trajectory
    memory: dict


def _event_parts(model: Model, y, gates: Gates, opts: RolloutOptions):
    """(contact info, per-foot force, depth, x, the flat event functions g, the
    strategies' block sizes) at the state `y`: what [`observe`][] and the location
    of events read (`jaxwalk._sim._events`)."""
    st = model.structure
    n = st.n_q
    info = contact_state_traced_once(model, y[:n], y[n:], gates)
    counts = foot_sums(model, jnp.ones(st.n_contacts))
    force = foot_sums(model, info.normal)
    depth = foot_max(model, info.depth)
    foot_x = foot_sums(model, info.x) / counts
    blocks = {s.event_key: s.event_values(model, opts, y)
              for s in st.strategies if s.event_key is not None}
    g = jnp.concatenate([foot_event_values(force, depth, foot_x, opts.force_threshold,
                                           opts.off_height),
                         *blocks.values()])
    return info, force, depth, foot_x, g, {k: v.shape[0] for k, v in blocks.items()}


def event_vector(model: Model, y, gates: Gates, opts: RolloutOptions):
    """The flat event functions at the state `y` (`jaxwalk._sim._events`)."""
    return _event_parts(model, y, gates, opts)[4]


def event_active(model: Model, sw: Switches, obs: Observation, opts: RolloutOptions):
    """Which event functions are located in time (`(ne,)` bool): the feet's
    forces always (foot-on and foot-off: the phases, the sections and the
    strategies that act there), a foot's clearance where it is held loaded
    with no force (`RolloutOptions.off_height`: its foot-off is the clearance's
    crossing), each strategy's where it says so (`Strategy.event_active`; all
    of them where it returns None, sized from `obs`). Otherwise the feet's
    clearance and lead only make the foot-above event, where ground clearance
    switches a contact on while its force is zero: at the end of the step,
    with no jump."""
    st = model.structure
    nf = st.n_feet
    held = obs.loaded & ~obs.cond[:nf] & (opts.off_height > 0)
    feet = jnp.concatenate([jnp.ones(nf, bool), held, jnp.zeros(nf, bool)])
    own = []
    for s in st.strategies:
        if s.event_key is not None:
            a = s.event_active(model, sw)
            own.append(jnp.ones_like(obs.own[s.event_key]) if a is None else a)
    return jnp.concatenate([feet, *own])


def observe(model: Model, t, y, gates: Gates, opts: RolloutOptions) -> Observation:
    """The [`Observation`][] the strategies read at (t, y)."""
    st = model.structure
    q = y[:st.n_q]
    info, force, depth, foot_x, g, sizes = _event_parts(model, y, gates, opts)
    ground = model.ground
    if st.guard_bodies:
        gp = guard_points(model, q)
        heights = gp[:, 1] - ground.height(gp[:, 0])
        guard, guard_k = jnp.min(heights), jnp.argmin(heights).astype(jnp.int32)
    else:
        guard, guard_k = jnp.asarray(jnp.inf), jnp.asarray(-1, dtype=jnp.int32)
    cond = g > 0
    loaded, above, own = split_conditions(cond, st.n_feet, sizes)
    return Observation(
        t=jnp.asarray(t, dtype=float),
        y=y,
        loaded=loaded,
        above=above,
        foot_force=force,
        foot_depth=depth,
        foot_x=foot_x,
        hip_height=q[1] - ground.height(q[0]),
        guard_height=guard,
        guard_index=guard_k,
        finite=jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(force)),
        g=g,
        cond=cond,
        own=own,
    )


def _save_sample(traj, due, ts, step, sw, n_save, sw_before=None):
    i = traj.count
    ii = jnp.minimum(i, n_save - 1)
    ys = step.interpolation.evaluate(jnp.clip(ts, step.t0, step.obs.t))

    def put(arr, val):
        return arr.at[ii].set(jnp.where(due, val, arr[ii]))

    energy = traj.energy
    if "energy" in sw.memory and sw_before is not None:
        h = step.obs.t - step.t0
        frac = jnp.clip((ts - step.t0) / jnp.where(h > 0, h, 1.0), 0.0, 1.0)
        e0, e1 = sw_before.memory["energy"], sw.memory["energy"]
        energy = put(energy, e0 + frac * (e1 - e0))
    return Trajectory(
        t=put(traj.t, ts),
        y=put(traj.y, ys),
        phase=put(traj.phase, sw.phase),
        contact_on=put(traj.contact_on, sw.contact_on),
        actuator=put(traj.actuator, sw.actuator),
        energy=energy,
        count=jnp.where(due, i + 1, i),
    )


def _select(pred, a, b):
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)


class SectionRecord(eqx.Module):
    """Per-step record of a rollout (`S = max_steps + 1` rows; row 0 is the
    initial state, row k the section that ends step k)."""

    section_t: Float[Array, " S"]
    section_y: Float[Array, "S ny"]
    section_lead: Int[Array, " S"]
    stats: Float[Array, "S 3"]
    marks: Float[Array, "S nm"]


class LoopState(eqx.Module):
    """Everything a rollout carries from one chunk to the next."""

    t: Float[Array, ""]
    y: Float[Array, " ny"]
    t_next: Float[Array, ""]
    solver_state: object
    controller_state: object
    made_jump: Bool[Array, ""]
    event_k: Int[Array, ""]  # the event the step to event_t ends at (-1: none)
    event_t: Float[Array, ""]
    sw: Switches
    obs: Observation
    n_accepted: Int[Array, ""]
    n_rejected: Int[Array, ""]
    n_iter: Int[Array, ""]
    record: SectionRecord
    trajectory: Trajectory


def _solver(opts: RolloutOptions):
    layout = StageLoop if opts.stages == "loop" else Unrolled
    solver = layout(SOLVERS[opts.solver]())
    controller = diffrax.PIDController(rtol=opts.rtol, atol=opts.atol, dtmax=opts.dt_max)
    return solver, controller


def _terms(model):
    return diffrax.ODETerm(
        lambda t, y, gates: vector_field_traced_once(model, y, gates.at(model, t)))


def _max_iters(opts: RolloutOptions):
    """Integration steps (accepted or rejected) after which a rollout stops."""
    return jnp.floor(50 * opts.t_max / opts.dt_max) + 10_000


def init_state(model: Model, y0, opts: RolloutOptions, phase0: int = DSLF, t0=0.0):
    """The [`LoopState`][] of a rollout from `y0` (at the start of `phase0`)."""
    st = model.structure
    y0 = jnp.asarray(y0, dtype=float)
    terms = _terms(model)
    solver, controller = _solver(opts)
    t0 = jnp.asarray(t0, dtype=float)
    gates0 = Gates.all_on(st)
    obs0 = observe(model, t0, y0, gates0, opts)
    sw = initial_switches(model, opts, obs0, phase0)
    gates0 = gates_of(sw)
    sstate = solver.init(terms, t0, t0 + opts.dt0, y0, gates0)
    t1, cstate = controller.init(
        terms, t0, t0 + opts.t_max, y0, opts.dt0, gates0, solver.func,
        solver.error_order(terms),
    )
    ny = y0.shape[0]
    s = opts.max_steps + 1
    record = SectionRecord(
        section_t=jnp.full((s,), jnp.nan).at[0].set(t0),
        section_y=jnp.full((s, ny), jnp.nan).at[0].set(y0),
        section_lead=jnp.full((s,), -1, dtype=jnp.int32).at[0].set(stance_foot(sw.phase)),
        stats=jnp.full((s, 3), jnp.nan),
        marks=jnp.full((s, sw.marks.shape[0]), jnp.nan),
    )
    ns = max(opts.n_save, 1)
    traj = Trajectory(
        t=jnp.full((ns,), jnp.nan).at[0].set(t0),
        y=jnp.full((ns, ny), jnp.nan).at[0].set(y0),
        phase=jnp.full((ns,), -1, dtype=jnp.int32).at[0].set(sw.phase),
        contact_on=jnp.zeros((ns, st.n_feet), dtype=bool).at[0].set(sw.contact_on),
        actuator=jnp.zeros((ns, len(st.actuator_pairs))).at[0].set(sw.actuator),
        energy=jnp.zeros((ns, jnp.shape(sw.memory.get("energy", jnp.zeros(0)))[0])),
        count=jnp.asarray(1 if opts.n_save > 0 else 0, dtype=jnp.int32),
    )
    zero = jnp.asarray(0, dtype=jnp.int32)
    state = LoopState(
        t=t0, y=y0, t_next=jnp.asarray(t1, dtype=float), solver_state=sstate,
        controller_state=cstate, made_jump=jnp.asarray(False),
        event_k=jnp.asarray(-1, dtype=jnp.int32), event_t=jnp.asarray(jnp.nan),
        sw=sw, obs=obs0,
        n_accepted=zero, n_rejected=zero, n_iter=zero, record=record, trajectory=traj,
    )
    return _tied_to(state, y0)


def _tied_to(tree, y0):
    """`tree` with every array leaf made to depend on `y0` (adding an exact zero):
    under `jax.vmap` or `jax.jvp` each leaf is then batched, or has a tangent, from
    the start, so the while loops' transformation rules find their carries' types
    at the first pass instead of tracing the loop body again and again (the
    step map's Newton pass traces in about a third of the time; the compiled
    program runs as fast and gives the same Jacobian bit for bit). The zero is
    -0.0, for which x + (-0.0) is x bit for bit, -0.0 and NaN included."""
    s = jnp.sum(0.0 * y0)
    nil = jnp.where(jnp.isfinite(s), -jnp.abs(s), -0.0)
    off = nil > 1.0  # False

    def tie(x):
        if not eqx.is_array(x):
            return x
        if jnp.issubdtype(x.dtype, jnp.inexact):
            return x + nil.astype(x.dtype)
        if x.dtype == jnp.bool_:
            return x | off
        return x + off.astype(x.dtype)

    return jax.tree_util.tree_map(tie, tree)


def running(state: LoopState, opts: RolloutOptions):
    """Whether a rollout still has work to do."""
    t_end = state.record.section_t[0] + opts.t_max
    return (
        (state.sw.outcome == WALKING)
        & (state.t < t_end)
        & (state.sw.n_steps < opts.max_steps)
        & (state.n_iter < _max_iters(opts))
    )


def _step(model, opts, terms, solver, controller, t_end, t0_run, s: LoopState,
          active=True):
    """One integration step (accepted or rejected) and the strategies after it;
    `active`: whether the cell still runs (a finished cell of a batch, stepped
    along with the others, locates no events)."""
    st = model.structure
    t, y, sw, prev = s.t, s.y, s.sw, s.obs
    t1 = jnp.minimum(s.t_next, t_end)
    gates = gates_of(sw)
    # Without a strategy that can make the force law jump, the solver never needs
    # to re-evaluate its first stage: made_jump is statically False.
    can_jump = any(x.changes_gates and not x.smooth_switching for x in st.strategies)
    y1, y_err, dense, sstate1, _ = solver.step(
        terms, t, t1, y, gates, s.solver_state, s.made_jump if can_jump else False
    )
    keep, nt0, nt1, _, cstate1, _ = controller.adapt_step_size(
        t, t1, y, y1, gates, y_err, solver.error_order(terms), s.controller_state
    )
    interp = solver.interpolation_cls(t0=t, t1=t1, **dense)
    obs1 = observe(model, t1, y1, gates, opts)
    accept, cut, event_k, event_t = keep, jnp.asarray(False), s.event_k, s.event_t
    # The step sizes the controller picks carry no derivatives: the rollout's
    # derivatives are those of the flow on the grid of steps, which moves only
    # with the times of located events (through the controller, the error
    # estimates' derivatives would feed back into the steps and grow).
    t_next = jnp.where(keep, t1, t) + jax.lax.stop_gradient(nt1 - nt0)
    cstate = cstate1
    if opts.locate_events:
        # A step that ends at a located crossing: that event takes its value
        # after the crossing there (its function is 0 there, to round-off).
        ne = obs1.cond.shape[0]
        ending = keep & (s.event_k >= 0) & (t1 == s.event_t)
        flip = ending & (jnp.arange(ne) == s.event_k)
        obs1 = obs1.with_conditions(jnp.where(flip, ~prev.cond, obs1.cond))
    # a foot held loaded until it is clear (RolloutOptions.off_height)
    obs1 = eqx.tree_at(lambda o: o.loaded, obs1,
                       held_loaded(prev.loaded, obs1.cond, st.n_feet, opts.off_height))
    if opts.locate_events:
        # Any other crossing in the step: the step is redone from its start to
        # the earliest one, located on its dense output (jaxwalk._sim._events),
        # so that the state there is an integration step's, not the dense
        # output's (less accurate, and not the same from one cut to the next).
        cut, t_cut, k = locate(
            lambda m, yy: event_vector(m, yy, gates, opts), model, t, t1, interp,
            prev, obs1, keep & active & event_active(model, sw, prev, opts) & ~flip,
            opts.dt_min, event_floors(st.n_feet, opts.force_threshold, ne))
        accept = keep & ~cut
        event_k = jnp.where(cut, k, jnp.where(accept, -1, s.event_k))
        event_t = jnp.where(cut, t_cut, s.event_t)
        t_next = jnp.where(cut, t_cut, t_next)
        cstate = _select(cut, s.controller_state, cstate1)
    # A rejected step is passed to the strategies as a null step (obs = prev).
    obs = _select(accept, obs1, prev)
    step = StepInfo(
        t0=t, y0=y, prev=prev, obs=obs, events=fire_events(prev, obs),
        interpolation=interp, gates=gates,
    )
    sw1 = sw
    jumped = jnp.asarray(False)
    for strategy in st.strategies:
        before = sw1
        sw1 = strategy.update(model, opts, step, sw1)
        if strategy.changes_gates and not strategy.smooth_switching:
            jumped = jumped | jnp.any(sw1.contact_on != before.contact_on) | jnp.any(
                sw1.actuator != before.actuator
            )
    if st.actuator_pairs:
        sw1 = gate_changes(model, sw, sw1, obs.t)
    # A collapsing step size ends the cell as diverged.
    sw1 = _decide(sw1, (nt1 - nt0) < opts.dt_min, DIVERGED, R_STEP_SIZE)
    traj = s.trajectory
    if opts.n_save > 0:
        i = traj.count
        ts = t0_run + i * opts.save_dt
        due = accept & (t1 >= ts) & (i < opts.n_save)
        traj = _save_sample(traj, due, ts, step, sw1, opts.n_save, sw)
    return LoopState(
        t=jnp.where(accept, t1, t),
        y=jnp.where(accept, y1, y),
        t_next=t_next,
        solver_state=_select(accept, sstate1, s.solver_state),
        controller_state=cstate,
        # switches changed after a rejected (null) step leave the solver's stored
        # first stage stale too: it is evaluated again either way
        made_jump=jnp.where(accept, jumped, s.made_jump | jumped),
        event_k=event_k,
        event_t=event_t,
        sw=sw1,
        obs=obs,
        n_accepted=s.n_accepted + accept.astype(jnp.int32),
        n_rejected=s.n_rejected + (~accept).astype(jnp.int32),
        n_iter=s.n_iter + 1,
        record=s.record,
        trajectory=traj,
    )


def _flush(state: LoopState, opts: RolloutOptions) -> LoopState:
    """Copy the pending sections into the record and empty the slots."""
    sw, rec = state.sw, state.record
    cap = opts.max_steps
    for p in range(N_PENDING):
        k = sw.n_steps - sw.pending_count + 1 + p
        ok = (p < sw.pending_count) & (k <= cap)
        kk = jnp.clip(k, 0, cap)

        def put(arr, val, ok=ok, kk=kk):
            return arr.at[kk].set(jnp.where(ok, val, arr[kk]))

        rec = SectionRecord(
            section_t=put(rec.section_t, sw.pending_t[p]),
            section_y=put(rec.section_y, sw.pending_y[p]),
            section_lead=put(rec.section_lead, sw.pending_lead[p]),
            stats=put(rec.stats, sw.pending_stats[p]),
            marks=put(rec.marks, sw.pending_marks[p]),
        )
    sw = eqx.tree_at(lambda s: s.pending_count, sw, jnp.zeros_like(sw.pending_count))
    return eqx.tree_at(lambda s: (s.sw, s.record), state, (sw, rec))


def advance(model: Model, state: LoopState, opts: RolloutOptions) -> LoopState:
    """Run one chunk: up to `opts.chunk` integration steps (fewer if the outcome is
    decided or the pending slots fill), then flush the pending sections."""
    terms = _terms(model)
    solver, controller = _solver(opts)
    t0_run = state.record.section_t[0]
    t_end = t0_run + opts.t_max
    n_start = state.n_iter

    def cond(s):
        return (
            running(s, opts)
            & (s.sw.pending_count < N_PENDING)
            & (s.n_iter - n_start < opts.chunk)
        )

    def body(s):
        return _step(model, opts, terms, solver, controller, t_end, t0_run, s,
                     running(s, opts))

    state = jax.lax.while_loop(cond, body, state)
    return _flush(state, opts)


def finalize(state: LoopState, opts: RolloutOptions) -> RolloutResult:
    """The [`RolloutResult`][] of a finished (or stopped) rollout."""
    sw, rec = state.sw, state.record
    still = sw.outcome == WALKING
    reason = jnp.where(
        still & (sw.reason == 0),
        jnp.where(sw.n_steps >= opts.max_steps, R_BUFFER, R_T_MAX),
        sw.reason,
    )
    ok = periodicity_test(sw.recent, opts.n_check, opts.eps_check)
    outcome = jnp.where(still & ok, PERIODIC, sw.outcome)
    reason = jnp.where(still & ok, R_PERIODIC, reason)
    periodic = outcome == PERIODIC
    gait = jnp.where(periodic, jnp.mean(sw.recent, axis=0), jnp.nan)
    return RolloutResult(
        outcome=outcome.astype(jnp.int32),
        reason=reason.astype(jnp.int32),
        reason_detail=jnp.where(reason == sw.reason, sw.detail, -1).astype(jnp.int32),
        t_end=state.t,
        y_end=state.y,
        n_steps=sw.n_steps,
        step_length=rec.stats[:, 0],
        step_period=rec.stats[:, 1],
        step_speed=rec.stats[:, 2],
        section_t=rec.section_t,
        section_y=rec.section_y,
        section_lead=rec.section_lead,
        step_marks=rec.marks,
        gait_length=gait[0],
        gait_period=gait[1],
        gait_speed=gait[2],
        n_accepted=state.n_accepted,
        n_rejected=state.n_rejected,
        trajectory=state.trajectory,
        memory=sw.memory,
    )


def rollout(
    model: Model,
    y0: Float[Array, " ny"],
    opts: RolloutOptions = RolloutOptions(),
    phase0: int = DSLF,
    t0: float = 0.0,
) -> RolloutResult:
    """Integrate one walker from `y0` (at the start of phase `phase0`) until its
    outcome is decided or `opts.t_max` is reached.

    **Arguments:**

    - `model`: the walker ([`Model`][jaxwalk.Model]); its arrays may be batched by
      an outer `jax.vmap`.
    - `y0`: initial state (q, qd), shape `(2 n_q,)`.
    - `opts`: [`RolloutOptions`][jaxwalk.RolloutOptions] (its floats may be traced).
    - `phase0`: phase the initial state is in (default DSLF, the Poincare section).

    **Returns:** a [`RolloutResult`][jaxwalk.RolloutResult].
    """
    state = init_state(model, y0, opts, phase0, t0)
    state = jax.lax.while_loop(
        lambda s: running(s, opts), lambda s: advance(model, s, opts), state
    )
    return finalize(state, opts)


_simulate = cached_jit(rollout)


def check_states(model: Model, y, what: str, *, batched: bool) -> None:
    """A ValueError naming `what` unless `y` is a walker state (q, qd) of shape
    `(2 n_q,)` (`batched`: `(n, 2 n_q)`, n >= 1) of real numbers; checked on the
    before tracing, where a wrong shape would fail deep inside a program."""
    import numpy as np

    if hasattr(y, "shape"):  # an array (no copy to the host, no wait for it)
        shape = tuple(y.shape)
    else:
        try:
            shape = np.shape(np.asarray(y, dtype=float))
        except (TypeError, ValueError):
            raise ValueError(f"{what}: not an array of numbers") from None
    width = 2 * model.structure.n_q
    want = ("n", width) if batched else (width,)
    if len(shape) != len(want) or shape[-1] != width or (batched and shape[0] < 1):
        raise ValueError(f"{what}: shape {shape}; the {model.structure.n_q}-coordinate "
                         f"walker's state (q, qd) has shape {want}")


def simulate(
    model: Model,
    y0: Float[Array, " ny"],
    opts: RolloutOptions = RolloutOptions(),
    phase0: int = DSLF,
    t0: float = 0.0,
) -> RolloutResult:
    """[`rollout`][] compiled: one program per walker structure and static
    options; the model's parameters, `y0`, `phase0`, `t0` and the traced options
    are arguments (a new gait's time budget, or a section where the other foot
    lands, runs the same program)."""
    check_states(model, y0, "simulate: y0", batched=False)
    return _simulate(model, jnp.asarray(y0, dtype=float), opts.traced(),
                     jnp.asarray(phase0, dtype=jnp.int32), jnp.asarray(t0, dtype=float))


def prefetch_simulate(model: Model, opts: RolloutOptions = RolloutOptions()) -> None:
    """Make [`simulate`][]'s program for `model` and the static fields of `opts`
    ready in the background ([`cached_jit`][jaxwalk._sim._programs.cached_jit]'s
    `prefetch`), while the caller does other work: a later `simulate(model, y0,
    opts', phase0, t0)` whose options differ from `opts` in traced fields only
    runs it without tracing or compiling."""
    y0 = jnp.zeros(2 * model.structure.n_q)
    _simulate.prefetch(model, y0, opts.traced(), jnp.asarray(DSLF, dtype=jnp.int32),
                       jnp.asarray(0.0, dtype=float))


def compile_simulate(model: Model, y0, opts: RolloutOptions = RolloutOptions(),
                     phase0: int = DSLF):
    """[`simulate`][]'s program compiled ahead of time for these arguments' shapes
    and static options: returns `run(model, y0, opts)`, which runs it (for any
    parameters, state and float options) without compiling."""
    t0 = jnp.asarray(0.0, dtype=float)  # as simulate passes it: the same program
    ph = jnp.asarray(phase0, dtype=jnp.int32)
    comp = _simulate.lower(model, jnp.asarray(y0, dtype=float), opts.traced(), ph,
                           t0).compile()

    def run(model, y0, opts):
        return comp(model, jnp.asarray(y0, dtype=float), opts.traced(), ph, t0)

    return run
