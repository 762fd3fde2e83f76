"""Robustness: the bisection brackets the true limit, checked by single rollouts
at both ends of each bracket; the command's JSON and bad input."""

import dataclasses
import json

import jax.numpy as jnp
import numpy as np

import jaxwalk as jw
from jaxwalk._cli import main
from jaxwalk._robustness import _gait_start


def test_brackets_hold_and_json(capsys):
    assert main(["robustness", "configs/compass.toml", "--json", "--resolution", "2e-3",
                 "--per-round", "8"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"step_up", "step_down", "leg_length", "resolution"}
    assert r["step_up"] >= 0 >= r["step_down"] and r["leg_length"] == 0.4143
    # Reference: one rollout per height, built from a config with the block set
    # by --set-style overrides (not the batched program): survival at the lower
    # end of each bracket, a fall (or no completed steps) at the upper end.
    cfg = jw.load_config("configs/compass.toml")
    y_s, phase0, lead, length, period = _gait_start(cfg)
    model = cfg.model()
    st = model.structure
    g = jw.Gates(contact=jnp.ones(2), actuator=jnp.zeros(0))
    from jaxwalk._dynamics import contact_state

    info = contact_state(model, jnp.asarray(y_s[:4]), jnp.asarray(y_s[4:]), g)
    x_f = float(np.asarray(info.x)[np.asarray(st.contact_feet) == lead].mean())
    for name in ("step_up", "step_down"):
        lo, hi = r["brackets"][name]
        assert abs(hi - lo) < 2e-3
        for h, alive in ((lo, True), (hi, False)):
            c = jw.load_config("configs/compass.toml", [
                f"ground.step_height={h}", f"ground.step_x0={x_f + 0.5 * length}",
                f"ground.step_x1={x_f + 1e3}"])
            opts = dataclasses.replace(c.options, stop_when_periodic=False, max_steps=6,
                                       t_max=8 * period)
            res = jw.simulate(c.model(), jnp.asarray(y_s), opts, phase0)
            ok = (jw.OUTCOME_NAMES[int(res.outcome)] in ("walking", "periodic")
                  and int(res.n_steps) >= 6)
            assert ok == alive, (name, h)


def test_bad_input(capsys):
    assert main(["robustness", "configs/compass.toml", "--resolution", "0"]) == 2
    assert "resolution" in capsys.readouterr().err
    assert main(["robustness", "configs/compass.toml", "--set",
                 "initial.omega_left_leg=3"]) == 2
    assert "no periodic gait" in capsys.readouterr().err
