"""Robustness: the bisection brackets the true limit, checked by single rollouts
at both ends of each bracket; the command's JSON and bad input."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import COMPASS_COARSE

import jaxwalk as jw
from jaxwalk import main
from jaxwalk.internal import Gait, block_models


def _landing_x(model, y, lead):
    """Mean slope x of the landing foot's contact points at a section state
    (written here from the contact geometry, apart from the code under test)."""
    from jaxwalk.internal import contact_state

    st = model.structure
    n = st.n_q
    g = jw.Gates.all_on(st)
    info = contact_state(model, jnp.asarray(y[:n]), jnp.asarray(y[n:]), g)
    return np.asarray(info.x)[np.asarray(st.contact_feet) == lead]


def _gait(cfg, walk):
    """(section state, phase, lead, step length, step period) of the config's walk
    into its gait (the session's `compass_walk`)."""
    g = Gait(cfg.model(), walk)
    return g.section_state, g.phase, g.lead, g.step_length, g.step_period


# The brackets' tests run on the coarser step cap (COMPASS_COARSE,
# tests/helpers.py), the command and the references alike.


@pytest.fixture(scope="module")
def coarse():
    """The compass config on the larger step, and its walk into its gait."""
    cfg = jw.load_config("configs/compass.toml", [COMPASS_COARSE])
    return cfg, jax.device_get(jw.simulate(cfg.model(), cfg.initial_state(), cfg.options))


# The same program serves any resolution. Brackets of 4 mm on the stone: two
# rounds each way (the first round's 8 heights are 17.8 mm apart); 20 mm on the
# plateau: one round.
@pytest.mark.parametrize("block,resolution", [("stone", 4e-3), ("plateau", 2e-2)])
def test_brackets_hold_and_json(capsys, coarse, block, resolution):
    assert main(["robustness", "configs/compass.toml", "--set", COMPASS_COARSE, "--json",
                 "--resolution", str(resolution), "--per-round", "8", "--block",
                 block]) == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"step_up", "step_down", "leg_length", "resolution", "block",
                      "block_span", "footfalls"}
    assert r["block"] == block
    assert r["step_up"] >= 0 >= r["step_down"] and r["leg_length"] == 0.4143
    # Reference: one rollout per height, built from a config with the block set
    # by --set-style overrides (not the batched program): survival at the lower
    # end of each bracket, a fall (or no completed steps) at the upper end.
    cfg, walk = coarse
    y_s, phase0, lead, length, period = _gait(cfg, walk)
    model = cfg.model()
    x_f = float(_landing_x(model, y_s, lead).mean())
    span = (x_f + 0.5 * length, x_f + (1.5 * length if block == "stone" else 1e3))
    np.testing.assert_allclose(r["block_span"], span, rtol=1e-12)
    for name in ("step_up", "step_down"):
        lo, hi = r["brackets"][name]
        assert abs(hi - lo) < resolution
        for h, alive in ((lo, True), (hi, False)):
            c = jw.load_config("configs/compass.toml", [
                COMPASS_COARSE, f"ground.step_height={h}", f"ground.step_x0={span[0]}",
                f"ground.step_x1={span[1]}"])
            # the config's own program (its time budget traced): survival is six
            # footfalls before any fall within the command's eight periods, or
            # the gait's own periodicity (flat ground: periodic after five)
            opts = dataclasses.replace(c.options, t_max=8 * period)
            res = jw.simulate(c.model(), jnp.asarray(y_s), opts, phase0)
            ok = (int(res.n_steps) >= 6
                  or jw.OUTCOME_NAMES[int(res.outcome)] == "periodic")
            assert ok == alive, (name, h)
            if block != "stone":
                continue
            # the study's stone: the next footfall lands on it, the one after past
            # its far edge (from the rollout's recorded footfalls)
            ys, leads = np.asarray(res.section_y), np.asarray(res.section_lead)
            for k, inside in ((1, True), (2, False)):
                if int(res.n_steps) < k:
                    continue
                x = _landing_x(model, ys[k], int(leads[k]))
                if inside:
                    assert np.all((x >= span[0]) & (x <= span[1])), (name, h, x, span)
                else:
                    assert np.all(x > span[1]), (name, h, x, span)
            if alive:
                np.testing.assert_allclose(r["footfalls"][name][0][0],
                                           _landing_x(model, ys[1], int(leads[1])).mean(),
                                           rtol=1e-9)


def test_both_limits_are_bracketed_in_each_call(coarse, monkeypatch):
    # The step-up and the step-down are independent searches: each round rolls
    # out both limits' heights in one call, each limit a block of its own (eight
    # cells: two blocks, one per device), so the test above's two rounds each
    # way take two calls, not four; the heights are its first round's.
    import sys

    rb = sys.modules[jw.robustness.__module__]
    calls, heights = [], []
    real_rollout, real_models = rb.batched_rollout, rb.block_models

    def rollout(models, ys, opts, **kw):
        calls.append((len(ys), kw.get("block")))
        return real_rollout(models, ys, opts, **kw)

    def models(cfg, hs, x0, x1):
        heights.append(np.asarray(hs))
        return real_models(cfg, hs, x0, x1)

    monkeypatch.setattr(rb, "batched_rollout", rollout)
    monkeypatch.setattr(rb, "block_models", models)
    cfg, _ = coarse
    r = jw.robustness(cfg, resolution=4e-3, per_round=8, progress=lambda m: None)
    assert calls == [(16, 8), (16, 8)]
    reach = 0.3 * r.leg_length  # the search's max_fraction of the leg
    np.testing.assert_allclose(heights[0], np.r_[np.linspace(0, reach, 8),
                                                 np.linspace(0, -reach, 8)], rtol=1e-12)
    up, down = heights[1][:8], heights[1][8:]
    assert up.min() >= 0 >= down.max()
    assert r.brackets["step_up"][0] in up and r.brackets["step_down"][0] in down


def test_zero_height_stone_leaves_the_gait_unchanged(compass_cfg, compass_walk):
    # A stone of zero height is flat ground: every footfall the same to round-off.
    cfg = compass_cfg
    y_s, phase0, lead, length, period = _gait(cfg, compass_walk)
    x_f = float(_landing_x(cfg.model(), y_s, lead).mean())
    # the config's own program (its time budget traced): on the gait, both end
    # periodic after the periodicity test's five footfalls
    opts = dataclasses.replace(cfg.options, t_max=8 * period)
    flat = jw.simulate(cfg.model(), jnp.asarray(y_s), opts, phase0)
    c = jw.load_config("configs/compass.toml", [
        "ground.step_height=0.0", f"ground.step_x0={x_f + 0.5 * length}",
        f"ground.step_x1={x_f + 1.5 * length}"])
    stone = jw.simulate(c.model(), jnp.asarray(y_s), opts, phase0)
    n = int(flat.n_steps)
    assert int(stone.n_steps) == n >= 5
    np.testing.assert_allclose(np.asarray(stone.section_y)[1:n + 1],
                               np.asarray(flat.section_y)[1:n + 1], rtol=0, atol=1e-12)


def test_block_models_keep_the_configs_strategies():
    # configs/kneed_walking.toml reads the hip law on the thighs, not the walker's
    # default (the leg lines): the models over the blocks must too, or the gait
    # does not even survive flat ground
    import equinox as eqx

    cfg = jw.load_config("configs/kneed_walking.toml")
    assert cfg.walker.build(cfg.params).structure != cfg.model().structure
    models = block_models(cfg, [0.0, 0.01], 0.3, 0.9)
    static = eqx.partition(models, eqx.is_array)[1]
    assert static.structure == cfg.model().structure
    assert np.asarray(models.ground.step_height).tolist() == [0.0, 0.01]


def test_stone_property_on_constructed_footfalls():
    # What robustness checks at each end of a stone's bracket (and refuses the
    # bracket when it fails): the first footfall on the stone, the next past it.
    from jaxwalk.internal import stone_holds

    fx = np.full((3, 4, 1), np.nan)
    fx[0, 1], fx[0, 2] = 0.5, 1.5     # on the stone [0.3, 1.0], then past it
    fx[1, 1], fx[1, 2] = 0.2, 0.6     # short of it
    fx[2, 1], fx[2, 2] = 0.5, 0.9     # the second footfall on it as well
    assert list(stone_holds(fx, 0.3, 1.0)) == [True, False, False]
    fx[0, 2] = np.nan                  # no second footfall (it fell): vacuous
    assert stone_holds(fx, 0.3, 1.0)[0]


def test_bad_input(capsys):
    assert main(["robustness", "configs/compass.toml", "--resolution", "0"]) == 2
    assert "resolution" in capsys.readouterr().err
    assert main(["robustness", "configs/compass.toml", "--set",
                 "initial.omega_left_leg=3"]) == 2
    assert "no periodic gait" in capsys.readouterr().err
