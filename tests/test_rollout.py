"""Rollouts: the compass gait, strategies, batching over states and parameters,
sharding, and failure codes."""

import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwalk as jw
import jaxwalk.internal as jwi
from jaxwalk import load_config
from jaxwalk.internal import DSLF, DSRF, LFS, RFS

FIELDS = ("outcome", "reason", "n_steps", "step_length", "step_period", "step_speed",
          "section_t", "section_y", "t_end", "y_end")


def assert_same(a, b, rtol=1e-9, atol=1e-12, index=None):
    for name in FIELDS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        if index is not None:
            x = x[index]
        np.testing.assert_allclose(x, y, rtol=rtol, atol=atol, err_msg=f"mismatch: {name}")


def test_compass_config_walks_to_a_periodic_gait(compass_walk):
    res = compass_walk
    assert jw.OUTCOME_NAMES[int(res.outcome)] == "periodic"
    length, period, speed = float(res.gait_length), float(res.gait_period), float(res.gait_speed)
    # A 0.41 m walker on 2 deg: steps of 0.1-0.3 m at 0.3-0.8 s.
    assert 0.1 < length < 0.3 and 0.3 < period < 0.8
    # In a periodic gait the hip advances one step length per step: the speed
    # (the hip's, averaged over the step between the sections) is length / period
    # to the gait's own spread (measured 2.6e-5; the periodicity test's eps_c =
    # 5e-5 m/s of ~0.4 m/s is 1.2e-4). A section taken at the end of the
    # integration step past the footfall instead of at its root is off by ~2e-4.
    np.testing.assert_allclose(speed, length / period, rtol=1e-4)
    n = int(res.n_steps)
    # Sections alternate between the feet, starting with a right landing.
    lead = np.asarray(res.section_lead)[: n + 1]
    assert lead[0] == 0 and np.all(lead[1:] == np.arange(1, n + 1) % 2)


def test_strategies_switch_in_order(compass_cfg):
    # 1.2 s (two and a half steps, too few for the periodicity test to end it)
    # sampled every millisecond into 2048 slots: the program of the compass
    # pictures' rollouts (tests/test_plots.py; the static options alike)
    opts = dataclasses.replace(compass_cfg.options, t_max=1.2, n_save=2048, save_dt=0.001)
    res = jw.simulate(compass_cfg.model(), compass_cfg.initial_state(), opts)
    tr = res.trajectory
    n = int(tr.count)
    t = np.asarray(tr.t)[:n]
    phase = np.asarray(tr.phase)[:n]
    on = np.asarray(tr.contact_on)[:n]
    # The phase sequence is DSLF, LFS, DSRF, RFS, DSLF, ... with no skips.
    changes = phase[np.r_[True, np.diff(phase) != 0]]
    expect = [DSLF, LFS, DSRF, RFS, DSLF, LFS, DSRF, RFS][: len(changes)]
    assert list(changes) == expect
    # Ground clearance: the right foot's contact goes off when DSLF ends (foot-off)
    # and comes back on before it lands (foot-above), then the left's likewise.
    t_lfs = t[np.argmax(phase == LFS)]
    t_dsrf = t[np.argmax(phase == DSRF)]
    off = t[np.argmax(~on[:, 1])]
    back = t[np.argmax((t > off) & on[:, 1])]
    assert abs(off - t_lfs) < 2e-3 and off < back < t_dsrf
    assert np.all(on[(t > t_lfs + 2e-3) & (t < back - 2e-3), 1] == False)  # noqa: E712
    assert np.all(on[t < t_lfs - 2e-3])


def test_footfall_phase_and_lead_are_inverse():
    # the phase a footfall starts and, from a result's `section_phase`, its foot
    assert [jwi.footfall_phase(k) for k in (0, 1)] == [DSLF, DSRF]
    for lead in (0, 1):
        assert jwi.footfall_lead(jw.PHASE_NAMES[jwi.footfall_phase(lead)]) == lead
    with pytest.raises(ValueError, match="'LFS': must be one of DSLF, DSRF"):
        jwi.footfall_lead("LFS")


def test_tolerance_convergence(compass_cfg):
    # The first three step periods converge as the tolerance tightens: each
    # tenfold tightening cuts the difference to a 1e-11 reference. The config's
    # own program (floats traced): 1.6 s holds three steps, too few for the
    # periodicity test (five) to end a rollout early.
    base = dataclasses.replace(compass_cfg.options, t_max=1.6, dt_max=1e-2)
    model, y0 = compass_cfg.model(), compass_cfg.initial_state()
    periods = {}
    for tol in (1e-5, 1e-7, 1e-9, 1e-11):
        r = jw.simulate(model, y0, dataclasses.replace(base, rtol=tol, atol=tol))
        assert float(r.t_end) == pytest.approx(1.6, abs=1e-9) and int(r.n_steps) >= 3
        periods[tol] = np.asarray(r.step_period)[1:4]
    errs = [np.max(np.abs(periods[t] - periods[1e-11])) for t in (1e-5, 1e-7, 1e-9)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-7


def test_tsit5_rollouts_converge_to_dopri5s(compass_cfg):
    # Another pair of the same order (Tsit5: its own tableau and dense output,
    # which locates the switches) against Dopri5 at 1e-11, an independent
    # integration of the same equations: the first three step periods and
    # footfall states converge to it as the tolerance tightens (measured at 1e-7,
    # 1e-9, 1e-11: periods 3.1e-7, 3.7e-9, 6.9e-11 s; states 6.4e-6, 8.3e-8,
    # 5.9e-10), each hundredfold tightening cutting both by 80 to 140 (bounds: 30,
    # and 5x the last figures). At 1e-7 it is not Dopri5 (they differ by 3e-7 s).
    base = dataclasses.replace(compass_cfg.options, t_max=1.6, dt_max=1e-2)
    model, y0 = compass_cfg.model(), compass_cfg.initial_state()

    def run(solver, tol):
        r = jw.simulate(model, y0, dataclasses.replace(base, solver=solver, rtol=tol,
                                                       atol=tol))
        assert int(r.n_steps) >= 3
        return np.asarray(r.step_period)[1:4], np.asarray(r.section_y)[1:4]

    ref_p, ref_y = run("dopri5", 1e-11)
    errs = [(np.abs(p - ref_p).max(), np.abs(y - ref_y).max())
            for p, y in (run("tsit5", tol) for tol in (1e-7, 1e-9, 1e-11))]
    for (p0, y0_), (p1, y1) in zip(errs, errs[1:]):
        assert p1 < p0 / 30 and y1 < y0_ / 30, errs
    assert errs[-1][0] < 3.5e-10 and errs[-1][1] < 3e-9, errs
    assert errs[0][0] > 1e-8, errs


@pytest.fixture(scope="module")
def short_opts(compass_cfg):
    # only the (traced) time budget differs from the config: the programs of
    # `simulate` and `batched_rollout` are shared with the other compass tests
    return dataclasses.replace(compass_cfg.options, t_max=0.7)


def perturbed_states(cfg, n, seed=0):
    rng = np.random.default_rng(seed)
    base = np.asarray(cfg.initial_state())
    y = np.tile(base, (n, 1))
    y[:, 6:] += rng.normal(scale=1.5, size=(n, 2))
    return jnp.asarray(y)


def test_a_program_compiled_for_one_device_is_loaded_for_the_other():
    # share_programs_across_devices (set by conftest, as jaxwalk.configure sets
    # it): the second CPU device gets the first one's executable from the
    # compile cache instead of compiling its own, and it computes the same bits
    import jax.numpy as jnp

    devs = jax.local_devices()[:2]
    hits = []

    def listen(event, **kw):
        if event == "/jax/compilation_cache/cache_hits":
            hits.append(event)

    def f(x):  # a program no other test compiles
        return jnp.sin(x) * 2.718281828 + jnp.cos(3.0 * x) ** 2

    x = np.linspace(0.0, 1.0, 7)
    floor = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.monitoring.register_event_listener(listen)
    try:
        a = jax.jit(f).lower(jax.device_put(x, devs[0])).compile()
        assert hits == []  # compiled, and written to the cache
        b = jax.jit(f).lower(jax.device_put(x, devs[1])).compile()
        assert len(hits) == 1  # loaded, not compiled
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", floor)
        jax.monitoring.unregister_event_listener(listen)
    ya, yb = a(jax.device_put(x, devs[0])), b(jax.device_put(x, devs[1]))
    assert yb.devices() == {devs[1]}
    np.testing.assert_array_equal(np.asarray(ya), np.asarray(yb))


def test_cpu_programs_are_keyed_by_device_count_processes_and_processor(monkeypatch):
    # The compile cache's key for the devices a CPU program runs on (as
    # share_programs_across_devices sets it): one device is keyed as any other
    # (of this process or another's), two devices apart from one, and another
    # kind of processor apart from this one (its programs are another
    # instruction set's).
    import hashlib
    import types

    from jax._src import cache_key

    from jaxwalk.internal import share_programs_across_devices

    assert share_programs_across_devices()

    def key(devices):
        h = hashlib.sha256()
        cache_key._hash_accelerator_config(h, np.array(devices, dtype=object))
        return h.hexdigest()

    d0, d1 = jax.local_devices()[:2]
    other = types.SimpleNamespace(platform="cpu", device_kind=d0.device_kind,
                                  process_index=1)  # a device of process 1
    assert key([d0]) == key([d1]) == key([other])
    assert key([d0, d1]) != key([d0])
    assert key([d0, other]) != key([d0, d1])  # devices of two processes
    here = key([d0])
    setup = sys.modules[share_programs_across_devices.__module__]
    monkeypatch.setattr(setup, "host_processor", lambda: "aarch64:asimd fp")
    assert key([d0]) != here

def test_batches_of_initial_states_equal_single_rollouts(compass_cfg, short_opts):
    model = compass_cfg.model()
    ys = perturbed_states(compass_cfg, 24)
    # blocks of 8 (vmapped rollouts), the programs of the sharding and blow-up
    # tests below; a plain `jax.vmap` of `rollout` is the parameter test's
    batch = jw.batched_rollout(model, ys, short_opts, block=8)
    outcomes = set()
    for i in range(24):
        r = jw.simulate(model, ys[i], short_opts)
        outcomes.add(int(r.outcome))
        assert_same(batch, r, index=i)
    assert len(outcomes) >= 2  # the sample spans more than one outcome


def test_vmap_over_parameter_sets_equals_single_rollouts(compass_cfg, short_opts):
    walker = compass_cfg.walker
    base = dict(compass_cfg.params)
    base.pop("case")
    cases = jwi.COMPASS_CASES
    params = {k: jnp.full(8, v) for k, v in base.items()}
    params["b"] = jnp.array([cases[i][0] for i in range(1, 7)] + [0.18, 0.2])
    params["r_g"] = jnp.array([cases[i][1] for i in range(1, 7)] + [0.11, 0.1])
    params["slope_deg"] = jnp.linspace(1.8, 2.3, 8)
    models = jax.vmap(walker.build)(params)
    y0 = compass_cfg.initial_state()
    batch = jax.jit(jax.vmap(lambda m: jw.rollout(m, y0, short_opts)))(models)
    for i in range(8):
        p = {k: v[i] for k, v in params.items()}
        assert_same(batch, jw.simulate(walker.build(p), y0, short_opts), index=i)
    # One compiled program served all eight: the parameters were traced.
    assert len({float(x) for x in np.asarray(batch.step_period)[:, 1]}) == 8


def test_sharded_batches_equal_vmap(compass_cfg, short_opts):
    assert len(jax.devices()) == 2
    model = compass_cfg.model()
    ys = perturbed_states(compass_cfg, 13, seed=1)  # odd: exercises padding
    # two blocks of 8: on two devices, one block each
    one = jw.batched_rollout(model, ys, short_opts, devices=1, block=8)
    two = jw.batched_rollout(model, ys, short_opts, devices=2, block=8)
    # Splitting across devices changes nothing, bit for bit. (Batches against
    # single rollouts: the batch test above and the cell map's.)
    assert_same(two, one, rtol=0, atol=0)


def test_chunk_size_does_not_change_results(compass_cfg, short_opts):
    model, y0 = compass_cfg.model(), compass_cfg.initial_state()
    ref = jw.simulate(model, y0, short_opts)
    before = _compilations()
    # 1: a flush after every step, the farthest from the default; 5: pending
    # sections flushed mid-step-count
    for chunk in (1, 5):
        got = jw.simulate(model, y0, dataclasses.replace(short_opts, chunk=chunk))
        assert_same(got, ref, rtol=0, atol=0)
    assert _compilations() == before  # the chunk length is traced: one program


def test_blown_up_cell_diverges_and_leaves_neighbours_alone(compass_cfg, short_opts):
    model = compass_cfg.model()
    ys = perturbed_states(compass_cfg, 13, seed=2)
    bad = ys.at[2, 6].set(1e6)
    # blocks of 8, as above: cells 0 to 7 share a block (and the program)
    ref = jw.batched_rollout(model, ys, short_opts, block=8)
    got = jw.batched_rollout(model, bad, short_opts, block=8)
    assert jw.OUTCOME_NAMES[int(got.outcome[2])] == "diverged"
    # a leg turning at 1e6 rad/s, above events.max_rate = 1e3: at the first step
    assert jw.REASON_NAMES[int(got.reason[2])] == "rate_limit"
    for i in (0, 1, 3):
        assert_same(got, jax.tree.map(lambda a: a[i], ref), index=i, rtol=0, atol=0)
    nan = ys.at[1, 7].set(jnp.nan)
    got = jw.batched_rollout(model, nan, short_opts, block=8)
    assert jw.OUTCOME_NAMES[int(got.outcome[1])] == "diverged"
    assert jw.REASON_NAMES[int(got.reason[1])] == "non_finite"
    assert np.isfinite(np.asarray(got.t_end)).all()


def test_fall_and_timeout_codes(compass_cfg):
    model = compass_cfg.model()
    y0 = np.asarray(compass_cfg.initial_state())
    # Thrown backwards: it falls.
    back = y0.copy()
    back[6:] = [3.0, 3.0]
    back[4] = -1.0
    r = jw.simulate(model, jnp.asarray(back), compass_cfg.options)
    assert jw.OUTCOME_NAMES[int(r.outcome)] == "fell"
    # the compass walker has no guard points: its falls are the hip's (measured
    # at 1.50 s, the hip below half a leg)
    assert jw.REASON_NAMES[int(r.reason)] == "hip_low"
    hip = np.asarray(r.y_end)[1] * np.cos(np.deg2rad(2.05))
    assert hip < 0.5 * model.ref_length
    # a smallest step larger than the contact's stiffness allows: the solver gives
    # up in the first touchdown (dt_min is traced: the same program)
    r = jw.simulate(model, jnp.asarray(y0),
                    dataclasses.replace(compass_cfg.options, t_max=0.7, dt_min=1e-4))
    assert jw.OUTCOME_NAMES[int(r.outcome)] == "diverged"
    assert jw.REASON_NAMES[int(r.reason)] == "step_size"
    # Standing still with legs apart on level ground, no phase change: timeout.
    cfg = load_config("configs/compass.toml", ["ground.slope_deg=0", "initial.omega_right_leg=0",
                                               "initial.omega_left_leg=0", "initial.theta_h=0.3",
                                               "events.phase_timeout=0.5"])
    r = jw.simulate(cfg.model(), cfg.initial_state(), cfg.options)
    assert jw.OUTCOME_NAMES[int(r.outcome)] == "timeout"
    assert jw.REASON_NAMES[int(r.reason)] == "phase_timeout"
    # the phase it stood in, the double support it started in
    assert jw.reason_detail(model.structure, int(r.reason), int(r.reason_detail)) \
        == "in DSLF"


def test_a_full_step_record_and_the_time_budget_are_told_apart(compass_cfg):
    # Reference: the rule as written (finalize): a rollout still walking when it
    # stops is `step_buffer_full` if its record holds max_steps footfalls, else
    # `t_max`. On a constructed loop state (the start, with its step count set),
    # without a rollout.
    import equinox as eqx

    from jaxwalk.internal import finalize, init_state

    model, opts = compass_cfg.model(), compass_cfg.options
    state = init_state(model, jnp.asarray(compass_cfg.initial_state()), opts)
    full = eqx.tree_at(lambda s: s.sw.n_steps, state,
                       jnp.asarray(opts.max_steps, dtype=jnp.int32))
    for s, reason in ((state, "t_max"), (full, "step_buffer_full")):
        r = finalize(s, opts)
        assert jw.OUTCOME_NAMES[int(r.outcome)] == "walking"
        assert jw.REASON_NAMES[int(r.reason)] == reason


_EVENTS = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **kw: _EVENTS.append(event))


def _compilations():
    """Programs traced or compiled so far in this process."""
    return sum(e.endswith(("jaxpr_trace_duration", "backend_compile_duration"))
               for e in _EVENTS)


def test_new_floats_compile_nothing(compass_cfg):
    # A sweep of gaits sets t_max, tolerances and thresholds per gait: the float
    # options are traced, so after the first call of each entry point no
    # program is traced or compiled again (only static fields would).
    model, y0 = compass_cfg.model(), compass_cfg.initial_state()
    ys = np.tile(np.asarray(y0), (3, 1))
    base = dataclasses.replace(compass_cfg.options, t_max=0.3)
    jw.simulate(model, y0, base)
    jw.batched_rollout(model, ys, base)
    before = _compilations()
    ends = set()
    for t_max, rtol, timeout in ((0.2, 1e-5, 2.0), (0.25, 1e-6, 1.5), (0.35, 2e-5, 3.0)):
        opts = dataclasses.replace(base, t_max=t_max, rtol=rtol, atol=rtol,
                                   phase_timeout=timeout)
        r = jw.simulate(model, y0, opts)
        b = jw.batched_rollout(model, ys, opts)
        ends.add(float(r.t_end))
        # the new values took effect: the rollouts stop at the new budget
        assert float(r.t_end) == pytest.approx(t_max, abs=1e-4)
        np.testing.assert_allclose(np.asarray(b.t_end), float(r.t_end), rtol=0, atol=1e-12)
    assert len(ends) == 3
    assert _compilations() == before
    # the counter sees compilations (a new program of any kind)
    jax.jit(lambda x: x + len(ends))(1.0)
    assert _compilations() > before
