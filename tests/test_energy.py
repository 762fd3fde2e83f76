"""Energy accounting: the balance closes over a periodic step and the passive
walkers' mechanical cost of transport is sin(gamma); the report command."""

import importlib
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxwalk import config_report, load_config, main
from jaxwalk.internal import powers, source_names


@pytest.fixture(scope="module", params=["compass", "flatfoot"])
def report(request):
    cfg = load_config(f"configs/{request.param}.toml")
    return cfg, config_report(cfg)[0]


def test_balance_closes_over_a_periodic_step(report):
    cfg, r = report
    b = r["balance"]
    # Reference: the work-energy identity d(stored)/dt = input power - losses,
    # which the accounting does not use (it integrates the powers; the stored
    # energy comes from the states). The residual is the integration error of
    # the rollout (rtol = atol = 1e-5 per step) and of the quadrature: measured
    # 1.2e-6 (compass) and 2.0e-7 (flat foot) of the step's input work. The
    # bound is 10x under the smallest loss that a dropped source would leave
    # unaccounted (the compass right foot's friction, 1.1e-4 of the losses; the
    # flat-foot toes' friction, 8.5e-4 and 9.6e-4).
    assert abs(b["relative_residual"]) < 1e-5, b
    # A periodic step returns to the same state: the stored energy changes by
    # the periodicity test's tolerance only.
    assert abs(b["stored_change"]) < 1e-3 * b["input"]


def test_passive_cost_of_transport_is_sin_gamma(report):
    cfg, r = report
    # Gravity work over weight times distance: sin(gamma) exactly for a periodic
    # gait (the centre of mass descends distance * sin(gamma)); the gait is
    # periodic to eps_c = 5e-5 m/s in speed, so 1e-3 relative.
    expected = math.sin(math.radians(cfg.params["slope_deg"]))
    assert r["mcot"] == pytest.approx(expected, rel=1e-3)
    losses = r["losses"]
    assert all(v["joules"] >= -1e-9 for v in losses.values())  # losses, not gains
    if cfg.walker.name == "flatfoot":
        assert losses["left ankle damping"]["joules"] > 0
        assert 0 < r["double_support"] < 0.5


def test_powers_against_hand_formulas():
    # Compass at a state with one foot in contact, sliding: gravity power
    # m g . v summed by hand, friction |F_t v_t|, contact damping
    # c_c delta^1.5 delta_dot^2 (F_n > 0) from the contact law's own quantities.
    from jaxwalk import Gates
    from jaxwalk.internal import contact_state

    cfg = load_config("configs/compass.toml", ["contact.smooth_depth=0",
                                               "contact.smooth_rate=0"])
    model = cfg.model()
    y = jnp.array([0.0, 0.4143 - 1e-4, 0.1, 0.0, 0.3, -0.05, -1.0, 0.4])
    g = Gates(contact=jnp.ones(2), actuator=jnp.zeros(0))
    p = np.asarray(powers(model, y, g))
    names = source_names(model.structure)
    gam, grav = math.radians(cfg.params["slope_deg"]), 9.81
    gv = grav * np.array([math.sin(gam), -math.cos(gam)])
    pm = cfg.params
    v_hip = np.asarray(y[4:6])
    total = pm["M"] * gv @ v_hip
    for i in (2, 3):
        v = v_hip + pm["b"] * float(y[4 + i]) * np.array([math.cos(y[i]), math.sin(y[i])])
        total += pm["m"] * gv @ v
    assert p[names.index("gravity")] == pytest.approx(total, rel=1e-12)
    info = contact_state(model, y[:4], y[4:], g)
    k = int(np.argmax(np.asarray(info.depth)))
    side = model.structure.contact_names[k]
    d, dd = float(info.depth[k]), float(info.depth_rate[k])
    assert float(info.normal[k]) > 0
    assert p[names.index(f"{side} contact damping")] == pytest.approx(
        pm["c_c"] * d**1.5 * dd**2, rel=1e-10)
    assert p[names.index(f"{side} friction")] == pytest.approx(
        abs(float(info.friction[k]) * float(info.slip[k])), rel=1e-12)


def test_report_command(capsys):
    assert main(["report", "configs/compass.toml", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    g = out["gaits"][0]
    # the command's report is the gait's: its speed the hip's over the step
    # (length / period, to the gait's spread: measured 2.6e-5), its cost of
    # transport gravity's work over weight times distance (sin gamma for a
    # passive gait, to 1e-3: the gait is periodic to eps_c), its Froude number
    # v / sqrt(g l) with the config's leg length and gravity
    assert g["speed"] == pytest.approx(g["step_length"] / g["step_period"], rel=1e-4)
    assert g["mcot"] == pytest.approx(math.sin(math.radians(2.05)), rel=1e-3)
    p = load_config("configs/compass.toml").params
    assert g["froude"] == pytest.approx(g["speed"] / math.sqrt(p["g"] * p["l"]), rel=1e-12)
    assert g["balance"]["relative_residual"] == pytest.approx(0.0, abs=1e-5)
    # the report's program made ready during the walk is the one that ran (a
    # prefetch whose key the report's rollout did not have would still wait here)
    rollout = importlib.import_module("jaxwalk._sim._rollout")
    assert rollout._simulate._ready == {} and rollout._simulate.programs
    assert main(["report", "configs/compass.toml", "--set", "initial.omega_left_leg=3"]) == 2
    assert "reaches no periodic gait" in capsys.readouterr().err
