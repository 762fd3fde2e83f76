"""Test-suite settings: float64 everywhere and two CPU devices (so that sharding
is exercised on any machine). Slow, exhaustive checks run with --runslow."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_num_cpu_devices", 2)


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run slow tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def compass_cfg():
    from jaxwalk._config import load_config

    return load_config("configs/compass.toml")
