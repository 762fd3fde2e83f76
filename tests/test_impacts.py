"""Strategies through an impact: rollouts that start from their state
(`events.start = "state"`: the phase and switches read from the initial state,
as after a rigid model's heel strike), a foot-off that ignores a rebound
(`events.off_height`), and the fall reasons that name what touched."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import Gates, load_config
from jaxwalk.internal import DSLF, LFS
from jaxwalk.internal import initial_switches as _initial_switches
from jaxwalk.internal import observe as _observe

# compiled once per walker: eagerly, each call would dispatch hundreds of small
# operations
observe = eqx.filter_jit(_observe)
initial_switches = eqx.filter_jit(_initial_switches)

LEFT_LOCK, RIGHT_LOCK, LEFT_ANKLE, RIGHT_ANKLE, LEFT_HIP, RIGHT_HIP = range(6)
# the right leg's angles in q (compass: the leg; kneed: thigh, shank, foot)
RIGHT_LEG = {"compass": [3], "kneed": [3, 5, 7]}


@eqx.filter_jit
def _depths(model, q):
    # each foot's deepest contact below the ground (m), from the model's contacts
    from jaxwalk.internal import contact_state, foot_max

    n = model.structure.n_q
    info = contact_state(model, q, jnp.zeros(n), Gates.all_on(model.structure))
    return foot_max(model, info.depth)


def after_rigid_strike(cfg, name, rise=0.3):
    """The config's footfall state changed into a rigid model's state just after
    a left heel strike: both feet touching the ground (depth 0), the left foot's
    deepest contact at rest, the right one rising at `rise` m/s."""
    model = cfg.model()
    y0 = np.asarray(cfg.initial_state(), float)
    n = model.structure.n_q
    q, qd = jnp.asarray(y0[:n]), jnp.asarray(y0[n:])
    # Newton on (hip height, right leg turned as one) for both depths 0
    cols = [1], RIGHT_LEG[name]

    def move(q, u):
        q = q.at[1].add(u[0])
        return q.at[jnp.array(cols[1])].add(u[1])

    @eqx.filter_jit
    def newton(u):
        f = lambda u: _depths(model, move(q, u))  # noqa: E731
        return u - jnp.linalg.solve(jax.jacfwd(f)(u), f(u))

    u = jnp.zeros(2)
    for _ in range(20):
        u = newton(u)
    q = move(q, u)
    assert np.max(np.abs(np.asarray(_depths(model, q)))) < 1e-12
    # velocities: the depths' rates are J qd; solve for the hip's vertical rate and
    # the right leg's rate that give (0, -rise)
    jac = eqx.filter_jit(jax.jacfwd(lambda q: _depths(model, q)))(q)
    a = jnp.stack([jac[:, 1], jac[:, jnp.array(cols[1])].sum(1)], 1)
    rest = jac @ qd.at[1].set(0.0).at[jnp.array(cols[1])].set(0.0)
    w = jnp.linalg.solve(a, jnp.array([0.0, -rise]) - rest)
    qd = qd.at[1].set(w[0]).at[jnp.array(cols[1])].set(w[1])
    # independent of the model's rates: central differences of the depths along qd
    h = 1e-7
    rate = (_depths(model, q + h * qd) - _depths(model, q - h * qd)) / (2 * h)
    np.testing.assert_allclose(np.asarray(rate), [0.0, -rise], atol=1e-6)
    return model, jnp.concatenate([q, qd])


@pytest.mark.parametrize("name", ["compass", "kneed"])
def test_a_start_after_a_rigid_heel_strike_reads_its_phase_and_switches(name):
    # Reference: the rule as written (initial_switches' docs) applied by hand to
    # a state built with a known foot motion: the landing foot touching and at
    # rest bears load, the rising one does not; one foot bearing load is its
    # single support (LFS), the rising foot's contact starts off (the compass
    # walker's ground clearance), its knee free and its hip torque on (kneed),
    # the stance ankle armed. The same state as a footfall keeps today's start:
    # DSLF, every contact on, both knees locked.
    cfg = load_config(f"configs/{name}.toml")
    model, y = after_rigid_strike(cfg, name)
    opts = cfg.options
    obs = observe(model, jnp.asarray(0.0), y, Gates.all_on(model.structure), opts)
    assert not bool(obs.loaded[1])  # no force on either foot: both touch at depth 0
    state = initial_switches(model, dataclasses.replace(opts, start="state"), obs, DSLF)
    foot = initial_switches(model, opts, obs, DSLF)
    assert int(state.phase) == LFS and int(foot.phase) == DSLF
    assert "start_from_state" not in state.memory
    gates = np.asarray(state.actuator)
    if name == "compass":
        assert np.asarray(state.contact_on).tolist() == [True, False]
    else:  # no ground clearance: contacts on; the rising leg swings free
        assert np.asarray(state.contact_on).tolist() == [True, True]
        assert gates[[LEFT_LOCK, RIGHT_LOCK]].tolist() == [1.0, 0.0]
        assert gates[[LEFT_HIP, RIGHT_HIP]].tolist() == [0.0, 1.0]
        assert np.asarray(state.memory["ankle_armed"]).tolist() == [True, False]
        assert np.asarray(foot.actuator)[[LEFT_LOCK, RIGHT_LOCK]].tolist() == [1.0, 1.0]
        assert np.asarray(foot.memory["ankle_armed"]).tolist() == [False, True]
    assert np.asarray(foot.contact_on).tolist() == [True, True]
    # the touch depth: lifted by half of it the landing foot still bears load,
    # by ten times it neither foot does
    from jaxwalk.internal import TOUCH_DEPTH, bearing_feet

    for lift, expect in ((0.5 * TOUCH_DEPTH, [True, False]), (10 * TOUCH_DEPTH, [False, False])):
        obs = observe(model, jnp.asarray(0.0), y.at[1].add(lift),
                      Gates.all_on(model.structure), opts)
        assert np.asarray(bearing_feet(model, obs)).tolist() == expect


def test_a_heel_rebound_fires_no_foot_off_with_a_clearance():
    # Reference: the rule as written (RolloutOptions.off_height) on a constructed
    # trace of one foot's conditions (force above the threshold, clear by
    # off_height): it loads, rebounds (force zero, still on the ground), loads
    # again, unloads, and lifts clear. With a clearance a loaded foot stays
    # loaded through the rebound and leaves at the lift only (one foot-on, one
    # foot-off); without one each fall of the force is a foot-off.
    from jaxwalk.internal import held_loaded

    trace = [(False, False), (True, False), (False, False), (True, False),
             (False, False), (False, True)]
    for off_height, ons, offs in ((1e-3, [1], [5]), (0.0, [1, 3], [2, 4])):
        loaded, on, off = jnp.zeros(2, bool), [], []
        for k, (force, clear) in enumerate(trace):
            cond = jnp.array([force, True, clear, True, False, False])
            new = held_loaded(loaded, cond, 2, jnp.asarray(off_height))
            on += [k] if bool(new[0] & ~loaded[0]) else []
            off += [k] if bool(loaded[0] & ~new[0]) else []
            assert bool(new[1])  # the other foot: loaded throughout
            loaded = new
        assert (on, off) == (ons, offs), off_height


def test_a_near_plastic_contact_walks_with_a_foot_off_clearance():
    # The flat-foot walker with highly damped contact (c_c / k_c = 100 s/m, 20
    # times the study's): its landing heel's force falls to zero for an instant
    # as the heel rebounds, which reads as a foot-off; ground clearance then
    # switches that foot's contact off, and with the other foot already off the
    # walker sinks through the ground (measured: hip low at 0.41 s, no footfall).
    # With a foot-off clearance of 0.1 mm it walks (measured: periodic, 1.173
    # m/s, steps of 0.585 m). Traced options: the same program.
    from jaxwalk import OUTCOME_NAMES, REASON_NAMES, simulate

    runs = {}
    for h in (0.0, 1e-4):
        cfg = load_config("configs/flatfoot.toml", ["contact.c_c=1e8", "integrate.t_max=2.5",
                                                   f"events.off_height={h}"])
        r = jax.device_get(simulate(cfg.model(), cfg.initial_state(), cfg.options))
        runs[h] = (OUTCOME_NAMES[int(r.outcome)], REASON_NAMES[int(r.reason)],
                   int(r.n_steps), float(r.t_end), np.asarray(r.step_length))
    assert runs[0.0][:3] == ("fell", "hip_low", 0) and runs[0.0][3] < 0.5, runs[0.0]
    out, reason, n, _, lengths = runs[1e-4]
    assert out == "walking" and n >= 3, runs[1e-4]
    # steps near the gait's 0.585 m (the first from the config's start, longer)
    assert np.all((0.5 < lengths[2:n + 1]) & (lengths[2:n + 1] < 0.7)), lengths


def test_a_fall_names_the_guard_phase_or_coordinate():
    # Reference: the rule as written (FailureDetection, reason_detail) on
    # constructed observations of the kneed walker, whose guards are the hip and
    # the two knees: a guard below the ground names that guard; a phase over its
    # timeout names the phase; a rate above max_rate names the coordinate.
    from jaxwalk import REASON_NAMES, FailureDetection, reason_detail
    from jaxwalk.internal import Events, StepInfo

    cfg = load_config("configs/kneed.toml")
    model, opts = cfg.model(), cfg.options
    st = model.structure
    assert st.guard_names == ("hip", "left knee", "right knee")
    y0 = cfg.initial_state()
    obs = observe(model, jnp.asarray(0.0), y0, Gates.all_on(st), opts)
    assert int(obs.guard_index) in (1, 2) and float(obs.guard_height) > 0  # a knee lowest
    sw0 = initial_switches(model, opts, obs, DSLF)
    fail = FailureDetection()

    def decided(**changes):
        o = obs
        for k, v in changes.items():
            o = eqx.tree_at(lambda x, k=k: getattr(x, k), o, v)
        no = jnp.zeros(2, bool)
        step = StepInfo(t0=jnp.asarray(0.0), y0=y0, prev=obs, obs=o,
                        events=Events(on=no, off=no, above=no, loaded=no),
                        interpolation=None)
        sw = fail.update(model, opts, step, sw0)
        return (REASON_NAMES[int(sw.reason)],
                reason_detail(st, int(sw.reason), int(sw.detail)))

    assert decided() == ("none", "")
    assert decided(guard_height=jnp.asarray(-1e-3), guard_index=jnp.asarray(2, jnp.int32)) \
        == ("guard_contact", "the right knee touched the ground")
    assert decided(t=jnp.asarray(opts.phase_timeout + 0.1)) == ("phase_timeout", "in DSLF")
    fast = y0.at[8 + 5].set(2 * opts.max_rate)  # the right shank's angular rate
    assert decided(y=fast) == ("rate_limit", "the right shank angle's rate")


def test_a_footfall_read_from_its_state_walks_as_the_footfall_start():
    # The compass config's initial state is a left footfall with both feet
    # loaded: read from the state (events.start = "state", through the config)
    # it is DSLF with both contacts on, the default start's switches, so the walk
    # is the same bit for bit.
    from jaxwalk import simulate

    runs = {}
    for start in ("footfall", "state"):
        cfg = load_config("configs/compass.toml", ["integrate.t_max=1.2",
                                                   f"events.start={start}"])
        assert cfg.options.start == start
        r = jax.device_get(simulate(cfg.model(), cfg.initial_state(), cfg.options))
        runs[start] = (int(r.n_steps), np.asarray(r.section_y), float(r.t_end))
    assert runs["state"][0] == runs["footfall"][0] >= 2
    np.testing.assert_array_equal(runs["state"][1], runs["footfall"][1])
    # After a rigid heel strike the trailing foot is already unloaded: started as
    # a footfall it never gets a foot-off, so the phase never leaves DSLF and the
    # walker takes no step (measured: falls, no footfall); read from the state
    # its contact starts off and the next footfall comes (measured at 0.31 s).
    model, y = after_rigid_strike(cfg, "compass", rise=0.05)
    steps = {}
    for start in ("footfall", "state"):
        opts = dataclasses.replace(cfg.options, start=start)
        r = jax.device_get(simulate(model, y, opts))
        steps[start] = (int(r.n_steps), float(r.section_t[1]))
    assert steps["footfall"][0] == 0, steps
    assert steps["state"][0] >= 1 and 0.2 < steps["state"][1] < 0.5, steps
