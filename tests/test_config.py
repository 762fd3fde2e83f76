"""Config.with_values and Config.batched_model: parameters by name, every check of
the loader, a batched model equal to the models built one at a time."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import jaxwalk as jw


@pytest.fixture(scope="module")
def cfg():
    return jw.load_config("configs/compass.toml")


def test_with_values_equals_the_same_override_at_load(cfg):
    a = cfg.with_values({"slope_deg": 2.5, "contact.k_c": 1.1e6})
    b = jw.load_config("configs/compass.toml", ["ground.slope_deg=2.5", "contact.k_c=1.1e6"])
    assert a.params == b.params
    assert cfg.params["slope_deg"] != 2.5  # the original is left as it was


@pytest.mark.parametrize("values, message", [
    ({"nope": 1.0}, "no such parameter"),
    ({"ground.k_c": 1.0}, "no such parameter"),  # k_c is in [contact]
    ({"slope_deg": 100.0}, "slope_deg = 100.0: must be in"),
])
def test_with_values_refuses_what_the_loader_refuses(cfg, values, message):
    with pytest.raises(jw.ConfigError, match=message):
        cfg.with_values(values)


def test_batched_model_is_the_models_built_one_at_a_time(cfg):
    slopes = np.linspace(1.5, 3.0, 4)
    batched = cfg.batched_model({"slope_deg": slopes})
    for i, s in enumerate(slopes):
        one = cfg.with_values({"slope_deg": float(s)}).model()
        for a, b in zip(jax.tree_util.tree_leaves(batched), jax.tree_util.tree_leaves(one)):
            np.testing.assert_array_equal(np.asarray(a)[i], np.asarray(b))


@pytest.mark.parametrize("values, message", [
    ({"slope_deg": [1.0, 2.0], "params.l": [0.4, 0.4, 0.4]}, "one length"),
    ({"slope_deg": [[1.0]]}, "1-D array"),
    ({"params.l": [0.4, -1.0]}, "must be > 0"),
    ({}, "no parameter"),
])
def test_batched_model_refuses_bad_values(cfg, values, message):
    with pytest.raises(jw.ConfigError, match=message):
        cfg.batched_model(values)


def test_every_option_key_reaches_the_rollout_options():
    import dataclasses

    from jaxwalk.internal import OPTION_FIELDS, OPTION_KEYS

    fields = {f.name for f in dataclasses.fields(jw.RolloutOptions)}
    for sec, keys in OPTION_KEYS.items():
        for key in keys:
            field = key if sec == "integrate" else OPTION_FIELDS[(sec, key)]
            assert field in fields, (sec, key)
    # a value given in the file arrives in its field
    cfg = jw.load_config("configs/compass.toml", ["periodicity.eps=3e-5", "events.max_rate=500"])
    assert cfg.options.eps_check == 3e-5 and cfg.options.max_rate == 500
