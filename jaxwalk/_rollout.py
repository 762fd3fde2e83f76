"""Rollouts: a diffrax solver and step-size controller driven step by step inside a
`lax.while_loop`, with the event strategies updated after every accepted step.

`rollout` is a pure function of (model, initial state); `jax.vmap` it over initial
states and/or models (parameters) to run thousands of cells in one program. One
cell never raises: it ends with an outcome code.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._dynamics import (
    Gates,
    contact_state,
    foot_max,
    foot_sums,
    guard_points,
    vector_field,
)
from ._model import Model
from ._strategies import (
    DIVERGED,
    DSLF,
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
    gait_summary,
    initial_switches,
    periodicity_test,
)

SOLVERS = {
    "dopri5": diffrax.Dopri5,
    "tsit5": diffrax.Tsit5,
    "bosh3": diffrax.Bosh3,
}


class Trajectory(eqx.Module):
    """Samples of a rollout every `save_dt` (unused rows are NaN / -1).

    - `t (n_save,)`, `y (n_save, ny)`: time and state;
    - `phase (n_save,)`, `contact_on (n_save, nf)`: switches in force.
    - `count`: number of rows filled.
    """

    t: Float[Array, " n"]
    y: Float[Array, "n ny"]
    phase: Int[Array, " n"]
    contact_on: Bool[Array, "n nf"]
    count: Int[Array, ""]


class RolloutResult(eqx.Module):
    """Outcome of one rollout (batch dimensions in front under `vmap`).

    - `outcome`, `reason`: codes (`jaxwalk.OUTCOME_NAMES`, `jaxwalk.REASON_NAMES`).
    - `t_end`, `y_end`: where it stopped.
    - `n_steps`: steps completed; `step_length`, `step_period`, `step_speed` (S,):
      per-step statistics (index k = step k, index 0 NaN).
    - `section_t (S,)`, `section_y (S, ny)`, `section_lead (S,)`: the state at each
      Poincare section (start of each double support; 0 = left foot landed).
    - `gait_length`, `gait_period`, `gait_speed`: means over the last N_c steps when
      periodic, else NaN.
    - `n_accepted`, `n_rejected`: integration steps.
    - `trajectory`: a [`Trajectory`][] (empty when `n_save == 0`).
    """

    outcome: Int[Array, ""]
    reason: Int[Array, ""]
    t_end: Float[Array, ""]
    y_end: Float[Array, " ny"]
    n_steps: Int[Array, ""]
    step_length: Float[Array, " S"]
    step_period: Float[Array, " S"]
    step_speed: Float[Array, " S"]
    section_t: Float[Array, " S"]
    section_y: Float[Array, "S ny"]
    section_lead: Int[Array, " S"]
    gait_length: Float[Array, ""]
    gait_period: Float[Array, ""]
    gait_speed: Float[Array, ""]
    n_accepted: Int[Array, ""]
    n_rejected: Int[Array, ""]
    trajectory: Trajectory


def gates_of(sw: Switches) -> Gates:
    return Gates(contact=sw.contact_on.astype(float), actuator=sw.actuator)


def observe(model: Model, t, y, gates: Gates) -> Observation:
    """The [`Observation`][jaxwalk.Observation] the strategies read at (t, y)."""
    st = model.structure
    n = st.n_q
    q, qd = y[:n], y[n:]
    info, _ = contact_state(model, q, qd, gates)
    counts = foot_sums(model, jnp.ones(st.n_contacts))
    ground = model.ground
    if st.guard_bodies:
        g = guard_points(model, q)
        guard = jnp.min(g[:, 1] - ground.height(g[:, 0]))
    else:
        guard = jnp.asarray(jnp.inf)
    force = foot_sums(model, info.normal)
    return Observation(
        t=jnp.asarray(t, dtype=float),
        y=y,
        foot_force=force,
        foot_depth=foot_max(model, info.depth),
        foot_x=foot_sums(model, info.x) / counts,
        hip_height=q[1] - ground.height(q[0]),
        guard_height=guard,
        finite=jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(force)),
    )


def _select(pred, a, b):
    return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)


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
    - `opts`: static [`RolloutOptions`][jaxwalk.RolloutOptions].
    - `phase0`: phase the initial state is in (default DSLF, the Poincare section).

    **Returns:** a [`RolloutResult`][jaxwalk.RolloutResult].
    """
    st = model.structure
    strategies = st.strategies
    y0 = jnp.asarray(y0, dtype=float)
    terms = diffrax.ODETerm(lambda t, y, gates: vector_field(model, y, gates))
    solver = SOLVERS[opts.solver]()
    controller = diffrax.PIDController(rtol=opts.rtol, atol=opts.atol, dtmax=opts.dt_max)
    err_order = solver.error_order(terms)
    t0 = jnp.asarray(t0, dtype=float)
    t_max = jnp.asarray(opts.t_max, dtype=float)

    gates0 = Gates(
        contact=jnp.ones(st.n_feet), actuator=jnp.zeros(len(st.actuator_pairs))
    )
    obs0 = observe(model, t0, y0, gates0)
    sw = initial_switches(model, opts, obs0, phase0)
    sstate = solver.init(terms, t0, t0 + opts.dt0, y0, gates0)
    t1, cstate = controller.init(
        terms, t0, t_max, y0, opts.dt0, gates0, solver.func, err_order
    )
    ny = y0.shape[0]
    ns = max(opts.n_save, 1)
    traj = Trajectory(
        t=jnp.full((ns,), jnp.nan),
        y=jnp.full((ns, ny), jnp.nan),
        phase=jnp.full((ns,), -1, dtype=jnp.int32),
        contact_on=jnp.zeros((ns, st.n_feet), dtype=bool),
        count=jnp.asarray(0, dtype=jnp.int32),
    )
    if opts.n_save > 0:
        traj = eqx.tree_at(
            lambda tr: (tr.t, tr.y, tr.phase, tr.contact_on, tr.count),
            traj,
            (
                traj.t.at[0].set(t0),
                traj.y.at[0].set(y0),
                traj.phase.at[0].set(sw.phase),
                traj.contact_on.at[0].set(sw.contact_on),
                jnp.asarray(1, dtype=jnp.int32),
            ),
        )
    max_iters = int(50 * opts.t_max / opts.dt_max) + 10_000
    zero = jnp.asarray(0, dtype=jnp.int32)
    carry0 = (t0, y0, t1, sstate, cstate, jnp.asarray(False), sw, obs0, zero, zero,
              zero, traj)

    def cond(carry):
        t, _, _, _, _, _, sw, _, _, _, n_iter, _ = carry
        return (
            (sw.outcome == WALKING)
            & (t < t_max)
            & (sw.n_steps < opts.max_steps)
            & (n_iter < max_iters)
        )

    def body(carry):
        t, y, t1, sstate, cstate, made_jump, sw, prev, n_acc, n_rej, n_iter, traj = carry
        t1 = jnp.minimum(t1, t_max)
        gates = gates_of(sw)
        y1, y_err, dense, sstate1, _ = solver.step(
            terms, t, t1, y, gates, sstate, made_jump
        )
        keep, nt0, nt1, _, cstate1, _ = controller.adapt_step_size(
            t, t1, y, y1, gates, y_err, err_order, cstate
        )
        obs = observe(model, t1, y1, gates)
        step = StepInfo(
            t0=t,
            y0=y,
            prev=prev,
            obs=obs,
            events=fire_events(prev, obs, opts),
            interpolation=solver.interpolation_cls(t0=t, t1=t1, **dense),
        )
        sw1 = sw
        for strategy in strategies:
            sw1 = strategy.update(model, opts, step, sw1)
        g1 = gates_of(sw1)
        jumped = jnp.any(g1.contact != gates.contact) | jnp.any(
            g1.actuator != gates.actuator
        )
        sw1 = _decide(sw1, (nt1 - nt0) < opts.dt_min, DIVERGED, R_STEP_SIZE)
        if opts.n_save > 0:
            i = traj.count
            ts = t0 + i * opts.save_dt
            due = (t1 >= ts) & (i < opts.n_save)
            ii = jnp.minimum(i, opts.n_save - 1)
            ys = step.interpolation.evaluate(jnp.clip(ts, t, t1))
            traj1 = Trajectory(
                t=jnp.where(due, traj.t.at[ii].set(ts), traj.t),
                y=jnp.where(due, traj.y.at[ii].set(ys), traj.y),
                phase=jnp.where(due, traj.phase.at[ii].set(sw1.phase), traj.phase),
                contact_on=jnp.where(
                    due, traj.contact_on.at[ii].set(sw1.contact_on), traj.contact_on
                ),
                count=jnp.where(due, i + 1, i),
            )
        else:
            traj1 = traj
        # Accepted: take everything. Rejected: keep the old state, shrink the step
        # (a collapsing step size still ends the cell as diverged).
        sw_rej = _decide(sw, (nt1 - nt0) < opts.dt_min, DIVERGED, R_STEP_SIZE)
        new = (
            jnp.where(keep, t1, t),
            jnp.where(keep, y1, y),
            nt1,
            _select(keep, sstate1, sstate),
            cstate1,
            jnp.where(keep, jumped, made_jump),
            _select(keep, sw1, sw_rej),
            _select(keep, obs, prev),
            n_acc + keep.astype(jnp.int32),
            n_rej + (~keep).astype(jnp.int32),
            n_iter + 1,
            _select(keep, traj1, traj),
        )
        return new

    t, y, _, _, _, _, sw, _, n_acc, n_rej, n_iter, traj = jax.lax.while_loop(
        cond, body, carry0
    )
    still = sw.outcome == WALKING
    reason = jnp.where(
        still & (sw.reason == 0),
        jnp.where(sw.n_steps >= opts.max_steps, R_BUFFER, R_T_MAX),
        sw.reason,
    )
    ok = periodicity_test(sw.step_speed, sw.n_steps, opts.n_check, opts.eps_check)
    outcome = jnp.where(still & ok, PERIODIC, sw.outcome)
    reason = jnp.where(still & ok, R_PERIODIC, reason)
    length, period, speed = gait_summary(
        sw.step_length, sw.step_period, sw.step_speed, sw.n_steps, opts.n_check
    )
    periodic = outcome == PERIODIC
    nan = jnp.nan
    return RolloutResult(
        outcome=outcome.astype(jnp.int32),
        reason=reason.astype(jnp.int32),
        t_end=t,
        y_end=y,
        n_steps=sw.n_steps,
        step_length=sw.step_length,
        step_period=sw.step_period,
        step_speed=sw.step_speed,
        section_t=sw.section_t,
        section_y=sw.section_y,
        section_lead=sw.section_lead,
        gait_length=jnp.where(periodic, length, nan),
        gait_period=jnp.where(periodic, period, nan),
        gait_speed=jnp.where(periodic, speed, nan),
        n_accepted=n_acc,
        n_rejected=n_rej,
        trajectory=traj,
    )


simulate = eqx.filter_jit(rollout)


def outcome_name(code) -> str:
    from ._strategies import OUTCOME_NAMES

    return OUTCOME_NAMES[int(np.asarray(code))]
