"""How a program sets JAX up for jaxwalk: float64, the CPU cores as devices, and
the compile cache. The command line calls [`configure`][] first thing; a Python
program calls it before any other JAX work."""

from __future__ import annotations

import os


def configure(*, cpu_devices: int | None = None, cache_dir: str | None = None) -> None:
    """Set JAX up as the command line does, before any JAX computation:

    - float64 numerics (`jax_enable_x64`);
    - the CPU cores as `cpu_devices` separate devices (default: the
      `JAXWALK_CPU_DEVICES` environment variable, else every core), so that
      batches are split across them; kept as they are when JAX's backends are
      already running;
    - compiled programs kept on disk in `cache_dir` (default: the
      `JAXWALK_CACHE_DIR` environment variable, else `~/.cache/jaxwalk`; an empty
      string turns the cache off), every one of them, so that a second run of the
      same walker and options compiles nothing. An unwritable folder turns it off.
    """
    import jax

    jax.config.update("jax_enable_x64", True)
    if cache_dir is None:
        cache_dir = os.environ.get("JAXWALK_CACHE_DIR",
                                   os.path.join(os.path.expanduser("~"), ".cache", "jaxwalk"))
    if cache_dir:
        try:
            os.makedirs(cache_dir, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", cache_dir)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        except OSError:  # an unwritable home: compile every time
            pass
    n = cpu_devices or int(os.environ.get("JAXWALK_CPU_DEVICES", "0") or 0) or (
        os.cpu_count() or 1)
    try:
        jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:  # backends already initialised (embedded use): keep them
        pass
