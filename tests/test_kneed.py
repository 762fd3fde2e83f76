"""The kneed walker (the study's Example 3): knee stop geometry, the strategies' switch order,
the knee never hyperextending far, the energy balance of the powered gait, the
locked-knee limit against the flat-foot walker, and bad input."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwalk as jw
from jaxwalk import load_config, main
from jaxwalk.internal import (
    DSRF,
    LFS,
    RFS,
    Kinematics,
    lock_equilibrium,
    stop_elastic,
    stop_state,
)

WALK = "configs/kneed_walking.toml"  # on its gait; periodicity.eps = 5e-4 (see there)
LEFT_LOCK, RIGHT_LOCK, LEFT_ANKLE, RIGHT_ANKLE, LEFT_HIP, RIGHT_HIP = range(6)


# the recorded fixture's settings (static ones: one program for the tests that use them)
RECORDED = ["output.n_save=3001", "output.save_dt=0.001", "integrate.t_max=3.0",
            "periodicity.stop_when_periodic=false"]


def looped(opts):
    """`opts` with the Runge-Kutta stages in a loop (`stages = "loop"`), for this
    file's one-walker rollouts: the same method to rounding
    (tests/test_solvers.py), and on the kneed walker's recorded rollout half the
    compilation (6.8 s against 15.2 s) and half the run (2.4 s against 5.2 s),
    its samples 2.2e-16 apart (measured). The commands' rollouts keep the
    stages written out (benchmarks/README.md: "One walker's rollouts with the
    stages in a loop")."""
    return dataclasses.replace(opts, stages="loop")


def looped_config(cfg):
    """`cfg` whose rollouts take the stages in a loop (`looped`): the reports'
    (one walker, as above)."""
    return dataclasses.replace(cfg, options=looped(cfg.options))


@pytest.fixture(scope="module")
def recorded():
    """configs/kneed.toml (the study's values) from its own initial state, its
    first 3 s sampled every millisecond: three footfalls (checked below)."""
    cfg = load_config("configs/kneed.toml", RECORDED)
    r = jax.device_get(jw.simulate(cfg.model(), cfg.initial_state(), looped(cfg.options)))
    c = int(r.trajectory.count)
    tr = r.trajectory
    return cfg, r, np.asarray(tr.t[:c]), np.asarray(tr.y[:c]), np.asarray(tr.phase[:c]), \
        np.asarray(tr.actuator[:c])


_EVENTS = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **kw: _EVENTS.append(event))


def test_toggling_an_actuation_compiles_nothing(recorded):
    # ankle_actuation and hip_actuation switch a torque (its value, traced), not a
    # strategy: toggled, the recorded fixture's program runs (nothing compiled);
    # off is the torque at zero, bit for bit (tau_a = 0, k_h = 0); on and off
    # walk differently. 0.3 s of each (t_max is traced too).
    cfg0, *_ = recorded
    runs = {}
    def compiled():  # programs traced or compiled so far in this process
        return sum(e.endswith(("jaxpr_trace_duration", "backend_compile_duration"))
                   for e in _EVENTS)

    before = compiled()
    for name, sets in (("on", []), ("ankle off", ["strategies.ankle_actuation=false"]),
                       ("tau_a 0", ["params.tau_a=0"]),
                       ("hip off", ["strategies.hip_actuation=false"]),
                       ("k_h 0", ["params.k_h=0"])):
        cfg = load_config("configs/kneed.toml", RECORDED + sets)
        assert cfg.model().structure == cfg0.model().structure, name
        opts = looped(dataclasses.replace(cfg.options, t_max=0.3))
        r = jax.device_get(jw.simulate(cfg.model(), cfg.initial_state(), opts))
        runs[name] = np.asarray(r.y_end)
    assert compiled() == before
    np.testing.assert_array_equal(runs["ankle off"], runs["tau_a 0"])
    np.testing.assert_array_equal(runs["hip off"], runs["k_h 0"])
    assert np.abs(runs["ankle off"] - runs["on"]).max() > 1e-3
    assert np.abs(runs["hip off"] - runs["on"]).max() > 1e-3
    jax.jit(lambda x: x + len(runs))(1.0)  # the counter sees a new program
    assert compiled() > before


def test_a_switch_on_a_rejected_step_redoes_the_solver_first_stage(recorded):
    # Dopri5 keeps the vector field at a step's end as the next step's first
    # stage. A strategy may switch on a rejected step too (the push-off turns on
    # at the start of the rollout, whatever its first step does); the stored
    # stage, of the old switches, must then be evaluated again. Found at
    # rtol = atol = 1e-11: the first step was rejected, the stale stage (3.1e3
    # rad/s^2 off) made the error estimate 2.6 h at any step size h, and the cell
    # diverged on its first step (reason step_size, 12 rejections, none
    # accepted). The recorded fixture's program (its static options), 2 ms of it.
    tight = load_config("configs/kneed.toml", [*RECORDED, "integrate.t_max=0.002",
                                               "integrate.rtol=1e-11",
                                               "integrate.atol=1e-11"])
    r = jax.device_get(jw.simulate(tight.model(), tight.initial_state(), looped(tight.options)))
    assert jw.REASON_NAMES[int(r.reason)] == "t_max", jw.REASON_NAMES[int(r.reason)]
    assert int(r.n_accepted) > 50 and int(r.n_rejected) >= 1  # measured 138 and 1


def _first(mask, start=0):
    idx = np.nonzero(mask[start:])[0]
    assert idx.size, "event not reached"
    return start + int(idx[0])


def test_strategies_switch_at_their_events_in_order(recorded):
    cfg, r, t, y, phase, act = recorded
    assert int(r.n_steps) >= 2  # the first two footfalls are read below
    on = act > 0.5
    # start: both knees locked, the trailing (right) ankle armed, no hip torque
    assert on[0, LEFT_LOCK] and on[0, RIGHT_LOCK] and not on[0, [LEFT_HIP, RIGHT_HIP]].any()
    i_off_r = _first(phase == LFS)  # right foot-off: double support ends
    assert not on[i_off_r, RIGHT_LOCK] and on[i_off_r - 1, RIGHT_LOCK]  # knee unlocks
    assert on[i_off_r, RIGHT_HIP] and not on[i_off_r - 1, RIGHT_HIP]  # hip torque on
    assert not on[i_off_r, RIGHT_ANKLE]  # push-off ends just after toe-off
    i_lock_r = _first(on[:, RIGHT_LOCK], i_off_r)  # swing knee locks ...
    assert phase[i_lock_r] == LFS  # ... in single support
    knee_r = y[:, 3] - y[:, 5]
    assert knee_r[i_off_r:i_lock_r].max() > 0.3  # after flexing in the swing
    assert abs(knee_r[i_lock_r]) < 2e-3  # at the stop (straight)
    assert not on[i_lock_r, RIGHT_HIP] and on[i_lock_r - 1, RIGHT_HIP]  # hip off with it
    i_on_r = _first(phase == DSRF, i_lock_r)  # right heel lands after the lock
    # left ankle: armed at right foot-off, on at its largest compression, off at
    # left foot-off
    i_ank = _first(on[:, LEFT_ANKLE], i_off_r)
    i_off_l = _first(phase == RFS, i_on_r)
    assert i_off_r < i_ank < i_off_l and not on[i_off_l, LEFT_ANKLE]
    ankle_l = np.pi / 2 + y[:, 4] - y[:, 6]
    window = ankle_l[i_off_r:i_off_l]
    # 1 ms samples around a minimum whose rate turns at the switch: within 2e-3 rad
    assert ankle_l[i_ank] == pytest.approx(window.min(), abs=2e-3)
    assert ankle_l[i_ank] < np.deg2rad(cfg.params["theta_a0_deg"])  # compressed
    assert not on[i_off_l, LEFT_LOCK] and on[i_off_l, LEFT_HIP]  # and the left swing
    assert on[i_off_l, RIGHT_LOCK]  # the new stance knee stays locked


def test_knee_never_hyperextends_far(recorded):
    _, _, _, y, _, _ = recorded
    knees = np.stack([y[:, 2] - y[:, 4], y[:, 3] - y[:, 5]])
    # The lock pressed against the stop rests 0.03 deg past straight; the knee
    # strike overshoots that: bound it by 0.5 deg, a stiff stop's "never".
    assert np.rad2deg(-knees.min()) < 0.5
    assert -knees.min() > 0  # the stop, not the lock, is what holds it


@pytest.fixture(scope="module")
def walking_report():
    """The report of one step of the walking gait, from the config's initial state
    (a left footfall on the gait: no walk into it first; `jaxwalk report`'s own
    path is smoke-tested on the compass walker)."""
    cfg = looped_config(load_config(WALK))
    return jw.step_report(cfg, cfg.initial_state(), 0, period_hint=0.794)


def test_powered_energy_balance_closes(walking_report):
    r = walking_report
    b = r["balance"]
    # d(stored)/dt = input power - losses, integrated by the rollout and by
    # Simpson's rule. The knee strike is stiff (the stop: ~3e6 N m/rad); at the
    # config's rtol = atol = 1e-5 the residual measured -3.2e-4 of the step's input
    # work (integration error: 2e-5 at 1e-7). The bound, 1.5 times that, fails
    # when any loss of share 8e-4 or more is left out of the sum (every source but
    # the left knee stop's 4.0e-4, the right toe friction's 3.4e-4 and the right
    # heel's 6e-14 of this step; the left toe friction's 2.5e-3 is the next).
    assert abs(b["relative_residual"]) < 5e-4, b
    # periodic to 5e-4 m/s: the stored energy returns to within 1 % of the input
    assert abs(b["stored_change"]) < 1e-2 * b["input"]
    # level ground: gravity does no net work over a step (to the same 1 %)
    assert abs(r["inputs"]["gravity"]["joules"]) < 1e-2 * b["input"]
    assert r["mcot_expected"] is None  # powered: no slope to compare with
    # the actuators' shares of the input: measured 0.419 (ankle) and 0.581 (hip)
    shares = r["actuator_shares"]
    assert set(shares) == {"ankle push-off", "hip"}
    assert shares["ankle push-off"] == pytest.approx(0.419, abs=0.01)
    assert r["losses"]["left knee stop damping"]["joules"] > 0
    assert all(v["joules"] >= -1e-9 for v in r["losses"].values())


def test_powered_energy_balance_closes_through_a_ramped_release():
    # The knee locks released along a 10 ms ramp (params.knee_release_time,
    # traced: the walking report's program): the lock's torque during the ramp
    # is work the balance must count. Measured -2.2e-4 of the step's input at the
    # config's tolerances (-3.2e-4 released at once); with the powers taken at
    # the gates' values instead of the ramp's, 5.9e-3. Bound as the released-at-
    # once test's.
    cfg = looped_config(load_config(WALK, ["params.knee_release_time=0.01"]))
    r = jw.step_report(cfg, cfg.initial_state(), 0, period_hint=0.794)
    assert abs(r["balance"]["relative_residual"]) < 5e-4, r["balance"]


def test_stop_torque_is_the_gradient_of_its_energy():
    # Reference: the stop's elastic energy as a function of the angles; without
    # damping its torques are minus the energy's derivatives (autodiff).
    cfg = load_config("configs/kneed.toml", ["params.c_stop=0"])
    model = cfg.model()
    y = np.asarray(cfg.initial_state())
    q, qd = jnp.asarray(y[:8]), jnp.zeros(8)
    q = q.at[4].add(0.004)  # left shank further past straight
    energy = jax.grad(lambda q: stop_elastic(Kinematics(model, q, qd)))(q)
    tau = stop_state(Kinematics(model, q, qd)).torque
    np.testing.assert_allclose(tau[0], -energy[4], rtol=1e-10)  # on the shank
    np.testing.assert_allclose(-tau[0], -energy[2], rtol=1e-10)  # reaction on the thigh


def test_lock_and_stop_balance_at_the_initial_knee():
    # The initial knees rest at the hyperextension where the lock's torque and
    # the stop's balance. The stop's torque is the model's own (its contact
    # geometry, `stop_state`), not `lock_balance`'s closed form: a stop whose
    # geometry changed (its radius, exponent or lever) no longer balances the
    # lock at the equilibrium that `lock_equilibrium` solves for.
    cfg = load_config("configs/kneed.toml", ["params.c_stop=0"])
    p = cfg.params
    psi = float(lock_equilibrium(p))
    assert 0 < psi < np.deg2rad(0.1)
    y = np.asarray(cfg.initial_state())
    np.testing.assert_allclose([y[4] - y[2], y[5] - y[3]], psi, rtol=1e-12)  # both knees
    tau = np.asarray(stop_state(Kinematics(cfg.model(), jnp.asarray(y[:8]),
                                           jnp.zeros(8))).torque)
    lock = p["c_k1"] * np.exp(p["c_k2"] * psi)
    np.testing.assert_allclose(-tau, lock, rtol=1e-10)


def test_locked_unpowered_kneed_walker_is_the_flatfoot_walker():
    # Knees locked throughout, no actuation, a ground-clearance switch: the
    # thigh and shank move as one leg with the flat-foot walker's length, mass,
    # centre of mass and inertia (the study's values agree), so with the hip
    # spring off both walkers follow the same motion down the same slope.
    ff = load_config("configs/flatfoot.toml", ["params.k_h=0"])
    kn = load_config("configs/kneed.toml", [
        "params.k_a=364.73", "ground.slope_deg=1.567", "strategies.knee_lock='always'",
        "strategies.ankle_actuation=false", "strategies.hip_actuation=false",
        "strategies.ground_clearance=true",
        *[f"initial.{k}={v}" for k, v in ff.initial.items() if v is not None]])
    # The states at 0.1, 0.2, ..., 0.6 s: the samples of one rollout each (its
    # dense output at those times; the budget a little past the last, whose time
    # 6 * 0.1 rounds above 0.6).
    ends = {}
    for name, c in (("ff", ff), ("kn", kn)):
        opts = looped(dataclasses.replace(c.options, t_max=0.605, n_save=7, save_dt=0.1))
        r = jax.device_get(jw.simulate(c.model(), c.initial_state(), opts))
        assert float(r.t_end) == pytest.approx(0.605, abs=1e-9), name  # no event ends it
        assert int(r.trajectory.count) == 7, name
        np.testing.assert_allclose(r.trajectory.t[1:], np.arange(1, 7) / 10, atol=1e-12)
        ends[name] = np.asarray(r.trajectory.y[1:])
    ya, yb = np.stack(ends["ff"]), np.stack(ends["kn"])
    # The locked knee rests 0.03 deg past straight (a 0.2 mm shorter leg) and
    # gives by 1e-5 rad under load: hip and leg motions agree to 1 mm and 2 mrad.
    np.testing.assert_allclose(yb[:, :2], ya[:, :2], atol=1e-3)
    np.testing.assert_allclose(yb[:, 2:4], ya[:, 2:4], atol=2e-3)  # thighs vs legs
    np.testing.assert_allclose(yb[:, 6:8], ya[:, 4:6], atol=2e-3)  # feet


@pytest.mark.parametrize("config, sets, key", [
    ("configs/kneed.toml", ["params.c_k2=0"], "params.c_k2"),
    ("configs/kneed.toml", ["params.tau_a=-30"], "params.tau_a"),
    ("configs/kneed.toml", ["params.k_h=-25"], "params.k_h"),
    ("configs/kneed.toml", ["params.c_k1=-1"], "params.c_k1"),
    ("configs/kneed.toml", ["params.k_stop=1e6"], "params.k_stop"),
    ("configs/kneed.toml", ["strategies.knee_unlock='quiet'", "params.knee_quiet_rate=0"],
     "params.knee_quiet_rate"),
    ("configs/kneed.toml", ["strategies.knee_lock='sometimes'"], "strategies.knee_lock"),
    ("configs/flatfoot.toml", ["strategies.knee_lock='events'"], "strategies.knee_lock"),
    ("configs/compass.toml", ["strategies.hip_actuation=true"], "strategies.hip_actuation"),
])
def test_bad_actuation_input(capsys, tmp_path, config, sets, key):
    argv = ["cellmap", config, "--out", str(tmp_path / "out"), "--json"]
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and key in lines[0], err
    assert not (tmp_path / "out").exists()


def test_keys_and_report_fields(capsys, walking_report):
    assert main(["keys", "kneed"]) == 0
    out, _ = capsys.readouterr()
    for key in ("strategies.knee_lock", "strategies.knee_unlock", "params.c_k2",
                "params.knee_release_time", "events.off_height", "events.start"):
        assert key in out, key
    # The report's figures against their definitions, from the config's values
    # by hand: Froude v / sqrt(g l) with l = l_t + l_s + h_f; mCOT the powered
    # actuators' positive work over weight times distance, the weight the
    # parameters' masses summed (m_a + 2 (m_t + m_s + m_f)) times g.
    r = walking_report
    p = load_config(WALK).raw["params"]
    g = 9.81
    leg = p["l_t"] + p["l_s"] + p["h_f"]
    assert r["froude"] == pytest.approx(r["speed"] / np.sqrt(g * leg), rel=1e-12)
    weight = (p["m_a"] + 2 * (p["m_t"] + p["m_s"] + p["m_f"])) * g
    work = sum(a["positive_joules"] for a in r["actuators"].values())
    assert set(r["actuators"]) == {"left ankle push-off", "right ankle push-off",
                                   "left hip", "right hip"}  # the locks are passive
    assert r["mcot"] == pytest.approx(work / (weight * r["speed"] * r["step_period"]),
                                      rel=1e-12)
    # The step's marks: the trailing foot's foot-off ends the double support
    # (the energy accounting's first single-support time, another route to it);
    # with knee_unlock = foot_off the trailing knee is freed at that foot-off;
    # the swing knee locks later in the step, before the next footfall.
    m = {k: v[0] for k, v in r["marks"].items()}
    assert set(m) == {"foot_off", "knee_lock", "knee_release", "push_off"}
    assert m["foot_off"] == pytest.approx(r["double_support"] * r["step_period"], abs=1e-9)
    assert m["knee_release"] == m["foot_off"]
    assert m["foot_off"] < m["knee_lock"] < r["step_period"]


@pytest.mark.parametrize("reading", ["legs", "thighs", "blend"])
def test_hip_law_reads_the_angle_it_is_set_to(reading):
    # Reference: the hip-to-ankle leg lines computed by hand from the segment
    # lengths and angles (knee at l_t below the hip along the thigh, ankle l_s
    # further along the shank), or the thighs' angles; the torque is the study's
    # eq. 12, max(-k_h (theta - theta_h0), 0), on the swing thigh, its reaction
    # on the stance thigh. Both legs bent differently so the readings differ.
    # "blend": the leg lines weighed 0.3 against the thighs (params.hip_blend),
    # the homotopy between the two readings.
    from jaxwalk import Gates
    from jaxwalk.internal import actuator_angles, actuator_torques

    sets = ({"blend": ["strategies.hip_angle='legs'", "params.hip_blend=0.3"]}
            .get(reading, [f"strategies.hip_angle='{reading}'"]))
    cfg = load_config("configs/kneed.toml", sets)
    model, p = cfg.model(), cfg.params
    q = jnp.array([0.0, 0.9, 0.25, -0.2, -0.35, -0.22, 0.1, -0.1])  # left knee bent
    kin = Kinematics(model, q, jnp.zeros(8))
    lt, ls = p["l_t"], p["l_s"]

    def leg(thigh, shank):
        return np.arctan2(lt * np.sin(thigh) + ls * np.sin(shank),
                          lt * np.cos(thigh) + ls * np.cos(shank))

    legs, thighs = leg(0.25, -0.35) - leg(-0.2, -0.22), 0.25 - (-0.2)
    theta_left = {"legs": legs, "thighs": thighs,
                  "blend": 0.3 * legs + 0.7 * thighs}[reading]
    angles = actuator_angles(kin)
    # LEFT_HIP swings the left leg: its angle is left minus right
    np.testing.assert_allclose(float(angles[LEFT_HIP]), theta_left, rtol=1e-12)
    np.testing.assert_allclose(float(angles[RIGHT_HIP]), -theta_left, rtol=1e-12)
    gates = Gates(contact=jnp.ones(2), actuator=jnp.zeros(6).at[RIGHT_HIP].set(1.0))
    tau = actuator_torques(kin, gates)
    expect = max(-p["k_h"] * (-theta_left - p["theta_h0"]), 0.0)
    np.testing.assert_allclose(float(tau[RIGHT_HIP]), expect, rtol=1e-12)
    assert float(tau[LEFT_HIP]) == 0.0  # gated off
    if reading == "legs":  # the bent left knee's leg line trails its thigh
        assert theta_left < 0.25 - (-0.2)


@pytest.mark.parametrize("unlock", ["foot_off", "heel_strike", "impact_end", "quiet"])
def test_knee_unlocks_at_the_event_it_is_set_to(unlock):
    # Reference: the rule as written (the strategy's docs), applied by hand to
    # constructed events at the start state (both knees locked at the stop): a
    # locked knee frees at its own foot's foot-off; with heel_strike already at
    # the other foot's heel strike that starts the double support it trails in;
    # with impact_end at its foot-off but never while the other foot's heel
    # strike still compresses it (held from that foot-on until its compression
    # ends, then freed if its own foot has unloaded); with quiet at its foot-off
    # where the knee is quiet, else later, once it is (until its foot lands
    # again); and at nothing else (a foot-on outside that phase, a scuff, leaves
    # it locked).
    from jaxwalk import Gates
    from jaxwalk.internal import (
        DSLF,
        Events,
        KneeLock,
        StepInfo,
        initial_switches,
        observe,
    )

    cfg = load_config("configs/kneed.toml", [f"strategies.knee_unlock={unlock}"])
    model, opts = cfg.model(), cfg.options
    lock = next(s for s in model.structure.strategies if isinstance(s, KneeLock))
    assert lock.unlock == unlock
    y0 = cfg.initial_state()
    obs = observe(model, jnp.asarray(0.0), y0, Gates.all_on(model.structure), opts)
    sw0 = initial_switches(model, opts, obs, DSLF)
    impact, quiet = unlock == "impact_end", unlock == "quiet"
    # the flat conditions: loaded, clear, ahead (2 each), then the knee lock's
    # block (the stops' contact; with impact_end each foot's compression over,
    # with quiet each knee quiet)
    k0 = 6
    memory = {"impact_end": "knee_hold", "quiet": "knee_wait"}.get(unlock)

    def after(phase, on=(False, False), off=(False, False), loaded=(True, True),
              over=(False, False), hold=None):
        sw = eqx.tree_at(lambda s: s.phase, sw0, jnp.asarray(phase, jnp.int32))
        if hold is not None:
            sw = eqx.tree_at(lambda s: s.memory, sw, {**sw.memory,
                                                     memory: jnp.array(hold)})
        cond = obs.cond.at[:2].set(jnp.array(loaded))
        if memory:
            cond = cond.at[k0 + 2:k0 + 4].set(jnp.array(over))
        o = obs.with_conditions(cond)
        no = jnp.zeros(2, bool)
        ev = Events(on=jnp.array(on), off=jnp.array(off), above=no, loaded=o.loaded)
        step = StepInfo(t0=jnp.asarray(0.0), y0=y0, prev=obs, obs=o, events=ev,
                        interpolation=None)
        out = lock.update(model, opts, step, sw)
        locks = [bool(out.actuator[LEFT_LOCK] > 0.5), bool(out.actuator[RIGHT_LOCK] > 0.5)]
        return locks, [bool(h) for h in out.memory.get(memory, [])]

    if quiet:
        # The event functions after the stops' depths: the lock's quiet rate
        # (the config's 1 rad/s) minus the knee's rate, shank against thigh
        # (q: x, y, thighs, shanks, feet), located only while its knee waits
        y = np.asarray(y0).copy()
        y[8 + 4] += 0.25  # the left shank turning 0.25 rad/s against its thigh
        g = np.asarray(lock.event_values(model, opts, jnp.asarray(y)))
        base = np.asarray(lock.event_values(model, opts, y0))
        np.testing.assert_allclose(g[2:] - base[2:], [-0.25, 0.0], atol=1e-12)
        assert base[2] == pytest.approx(1.0 - abs(float(y0[8 + 4] - y0[8 + 2])), abs=1e-12)
        sw = eqx.tree_at(lambda s: s.memory, sw0, {**sw0.memory,
                                                  memory: jnp.array([False, True])})
        assert np.asarray(lock.event_active(model, sw)).tolist() == [True, True, False, True]
        # `over` is each knee quiet here. No event: both locked, none waits
        assert after(DSLF) == ([True, True], [False, False])
        # the right foot's foot-off with its knee still moving: held, waiting
        assert after(DSLF, off=(False, True), loaded=(True, False)) == (
            [True, True], [False, True])
        # quiet at its foot-off: freed at once
        assert after(DSLF, off=(False, True), loaded=(True, False),
                     over=(True, True)) == ([True, False], [False, False])
        # waiting, then quiet: freed
        assert after(LFS, loaded=(True, False), over=(False, True),
                     hold=[False, True]) == ([True, False], [False, False])
        # waiting, the left knee quiet: nothing freed on the right
        assert after(LFS, loaded=(True, False), over=(True, False),
                     hold=[False, True]) == ([True, True], [False, True])
        # waiting, and the right foot lands: the wait ends, the knee locked
        assert after(DSRF, on=(False, True), hold=[False, True]) == (
            [True, True], [False, False])
        # quiet without a foot-off frees nothing
        assert after(LFS, over=(True, True), hold=[False, False]) == (
            [True, True], [False, False])
        return

    # at a left footfall (DSLF) the trailing right knee is held through the impact
    assert after(DSLF)[1] == ([False, True] if impact else [])
    assert after(DSLF)[0] == [True, True]  # no event: both stay locked
    # the right foot's foot-off frees the right knee, except while it is held
    off_r = after(DSLF, off=(False, True), loaded=(True, False))
    assert off_r[0] == ([True, True] if impact else [True, False])
    assert after(LFS, off=(False, True), hold=[False, False] if impact else None,
                 loaded=(True, False))[0] == [True, False]
    # the right heel strike starts DSRF, the double support the left leg trails in
    strike = after(DSRF, on=(False, True), hold=[False, False] if impact else None)
    assert strike[0] == ([False, True] if unlock == "heel_strike" else [True, True])
    if impact:
        assert strike[1] == [True, False]  # the left knee now held
        # the left foot-off during the impact: still locked, still held
        assert after(DSRF, off=(True, False), loaded=(False, True),
                     hold=[True, False]) == ([True, True], [True, False])
        # the right foot's compression ends: the left knee freed where its foot
        # has unloaded, else only released from the hold (freed at its foot-off)
        assert after(DSRF, loaded=(False, True), over=(False, True),
                     hold=[True, False]) == ([False, True], [False, False])
        assert after(DSRF, loaded=(True, True), over=(False, True),
                     hold=[True, False]) == ([True, True], [False, False])
        # the left foot's compression ending frees nothing on the left
        assert after(DSRF, loaded=(False, True), over=(True, False),
                     hold=[True, False]) == ([True, True], [True, False])
    # a right foot-on in single support (a scuff) frees nothing
    assert after(LFS, on=(False, True), hold=[False, False] if impact else None)[0] == [
        True, True]


def test_a_knee_lock_with_an_unknown_release_is_refused():
    from jaxwalk import KneeLock

    structure = load_config("configs/kneed.toml").model().structure
    assert KneeLock(stops=(0, 1), locks=(0, 1)).check(structure) == ""
    msg = KneeLock(stops=(0, 1), locks=(0, 1), unlock="later").check(structure)
    assert "KneeLock.unlock 'later'" in msg and "impact_end" in msg


def test_a_released_lock_falls_along_its_ramp():
    # Reference: the ramp written out, 1 - (10 s^3 - 15 s^4 + 6 s^5) of the old
    # gate at the fraction s of the release time (and its ends flat to second
    # order: the gap from 1 and 0 within 10 s^3, 10 (1 - s)^3). Only a lowered
    # gate of an actuator with a release time ramps: a raised gate, or the
    # ankle's (release time 0), takes its value at once.
    from jaxwalk import Gates

    release = 0.02
    model = load_config("configs/kneed.toml",
                        [f"params.knee_release_time={release}"]).model()
    np.testing.assert_array_equal(np.asarray(model.actuator_release),
                                  [release, release, 0, 0, 0, 0])
    t0 = 0.3
    gates = Gates(contact=jnp.ones(2), actuator=jnp.array([0.0, 1.0, 0.0, 0, 0, 0]),
                  actuator_from=jnp.array([1.0, 0.0, 1.0, 0, 0, 0]),
                  actuator_t=jnp.full(6, t0))
    for s in (0.0, 1e-3, 0.25, 0.5, 0.75, 1 - 1e-3, 1.0, 1.5):
        g = np.asarray(gates.at(model, t0 + s * release).actuator)
        c = min(s, 1.0)
        expect = 1.0 - (10 * c**3 - 15 * c**4 + 6 * c**5)
        np.testing.assert_allclose(g[LEFT_LOCK], expect, rtol=0, atol=1e-14)  # round-off
        assert g[RIGHT_LOCK] == 1.0 and g[LEFT_ANKLE] == 0.0  # at once
    g = lambda s: float(gates.at(model, t0 + s * release).actuator[LEFT_LOCK])  # noqa: E731
    assert 1.0 - g(1e-3) <= 10 * 1e-9 and g(1 - 1e-3) <= 10 * 1e-9
    assert gates.at(model, t0).actuator[LEFT_LOCK] == 1.0
    # without the record of the last change every gate is its value
    plain = Gates(contact=jnp.ones(2), actuator=gates.actuator)
    assert plain.at(model, t0 + 0.001) is plain


def test_the_study_config_walks_its_first_footfalls(recorded):
    # configs/kneed.toml at the Table VII values (hip law on the leg lines) from its
    # own initial state: three footfalls in its first 3 s, each a step forward of
    # about a leg's length (0.5 to 0.7 m in about 0.9 to 1 s). Only the first
    # footfalls are asked for: the motion after them is not periodic, and how it
    # goes on can hang on the last bits of the state (see the README).
    _, r, _, _, _, _ = recorded
    assert jw.OUTCOME_NAMES[int(r.outcome)] == "walking"
    n = int(r.n_steps)
    assert n >= 3
    lengths, periods = np.asarray(r.step_length)[1:n + 1], np.asarray(r.step_period)[1:n + 1]
    assert np.all((0.5 < lengths) & (lengths < 0.7)), lengths
    assert np.all((0.85 < periods) & (periods < 1.05)), periods
