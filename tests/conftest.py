"""Test-suite settings: float64 everywhere, two CPU devices (so that sharding
is exercised on any machine) and jaxwalk's CPU compiler options; compiled
programs kept in a folder of the test run (never the user's
`~/.cache/jaxwalk`), shared by the tests, the parallel
workers (`-n 2`, set in pyproject.toml; `-n 0` runs in one process) and the
subprocesses of the multi-process tests; one thread runs each process's
programs. Slow, exhaustive
checks run with --runslow; the multi-process tests carry the `distributed`
marker (`pytest -m distributed` runs them alone, `-m "not distributed"` skips
them)."""

import os
import shutil
import tempfile

import jax
import pytest

# One folder for the whole run: made by the first process (the controller when
# the tests run in parallel workers, which inherit it and share its compiled
# programs), removed by that process at the end.
_OWNER = "JAXWALK_TEST_DIR" not in os.environ
if _OWNER:
    os.environ["JAXWALK_TEST_DIR"] = tempfile.mkdtemp(prefix="jaxwalk-tests-")
_CACHE = os.environ["JAXWALK_TEST_DIR"]
os.environ["JAXWALK_CACHE_DIR"] = os.path.join(_CACHE, "jit")
os.environ["MPLCONFIGDIR"] = os.path.join(_CACHE, "matplotlib")

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_num_cpu_devices", 2)
jax.config.update("jax_compilation_cache_dir", os.environ["JAXWALK_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
# as `jaxwalk.configure` does: XLA's CPU options (in XLA_FLAGS, which the
# workers and subprocesses inherit), and the second device loads what the first
# compiled
from jaxwalk.internal import (  # noqa: E402
    share_programs_across_devices,
    use_cpu_compiler_options,
    use_cpu_threads,
)

use_cpu_compiler_options()
share_programs_across_devices()
# one thread runs each process's programs (XLA's CPU backend starts later, at the
# first computation): the two workers, and the subprocesses, which inherit it,
# share two cores without handing their small steps between them
use_cpu_threads(1)


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run slow tests")


# The files that take longest (mostly compilation), longest first. They are run
# first, so that the two workers, which take whole files in turn, end together
# instead of one waiting on the other's last long file.
LONG_FIRST = ("test_kneed.py", "test_docs.py", "test_cellmap.py", "test_continuation.py",
              "test_stepmap.py", "test_events.py", "test_distributed.py", "test_rollout.py",
              "test_solvers.py", "test_dynamics.py", "test_plots.py", "test_design.py",
              "test_robustness.py", "test_energy.py", "test_programs.py", "test_impacts.py",
              "test_cli.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONG_FIRST)}
    # a stable sort: the tests of a file keep their order
    items.sort(key=lambda it: rank.get(os.path.basename(str(it.fspath)), len(rank)))
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def pytest_unconfigure(config):
    if _OWNER:
        shutil.rmtree(_CACHE, ignore_errors=True)


@pytest.fixture(scope="session")
def compass_cfg():
    from jaxwalk import load_config

    return load_config("configs/compass.toml")


@pytest.fixture(scope="session")
def compass_walk(compass_cfg):
    """The compass config's initial state walked into its periodic gait (one
    rollout shared by every test that starts from the gait)."""
    import jaxwalk as jw

    return jax.device_get(jw.simulate(compass_cfg.model(), compass_cfg.initial_state(),
                                      compass_cfg.options))
