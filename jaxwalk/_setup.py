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
      A program compiled for one CPU device is loaded from there for the others
      ([`share_programs_across_devices`][]).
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
            share_programs_across_devices()
        except OSError:  # an unwritable home: compile every time
            pass
    n = cpu_devices or int(os.environ.get("JAXWALK_CPU_DEVICES", "0") or 0) or (
        os.cpu_count() or 1)
    try:
        jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:  # backends already initialised (embedded use): keep them
        pass


def share_programs_across_devices() -> bool:
    """Let one compiled CPU program serve every CPU device through the compile
    cache.

    A batched run compiles its block program once per device it runs on. JAX's
    compile cache keys a program by its device assignment too, except on GPUs,
    where it leaves the assignment out so that one entry serves every device; a
    CPU program is the same machine code for any core, so jaxwalk leaves it out on
    CPUs as well. The second device then loads what the first compiled (the same
    executable: results are bit for bit those of a compilation of its own) instead
    of compiling it again, which halves the compilation of a two-core run. Needs
    the compile cache (see [`configure`][]); returns False, changing nothing, when
    this JAX version keys its cache differently."""
    try:
        from jax._src import cache_key
    except ImportError:  # pragma: no cover - another JAX layout
        return False
    orig = getattr(cache_key, "_hash_serialized_compile_options", None)
    if orig is None:  # pragma: no cover
        return False
    if getattr(orig, "_jaxwalk_shared", False):
        return True
    import inspect

    if "strip_device_assignment" not in inspect.signature(orig).parameters:
        return False  # pragma: no cover

    def hash_options(hash_obj, compile_options, strip_device_assignment=False):
        return orig(hash_obj, compile_options, strip_device_assignment=True)

    hash_options._jaxwalk_shared = True
    cache_key._hash_serialized_compile_options = hash_options
    return True
