"""How a program sets JAX up for jaxwalk: float64, the CPU cores as devices, the
CPU compiler's options and the compile cache. The command line calls
[`configure`][] first thing; a Python program calls it before any other JAX work."""

from __future__ import annotations

import functools
import glob
import os

CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": "false"}
"""XLA's options for CPU programs that jaxwalk sets (through `XLA_FLAGS`: see
[`use_cpu_compiler_options`][jaxwalk._setup.use_cpu_compiler_options]).
`xla_cpu_use_fusion_emitters = false`: XLA's CPU compiler emits its fusions the
way it did before its MLIR emitters. On the walkers' programs (thousands of
scalar expressions in a loop) that compiles in about two thirds of the time; the
steps cost about the same at large batches and can cost more at small ones
(benchmarks/README.md, "Design measurements", gives the figures)."""


def configure(*, cpu_devices: int | None = None, cache_dir: str | None = None,
              cpu_threads: int | None = None) -> None:
    """Set JAX up as the command line does, before any JAX computation:

    - float64 numerics (`jax_enable_x64`);
    - the CPU cores as `cpu_devices` separate devices (default: the
      `JAXWALK_CPU_DEVICES` environment variable, else every core), so that
      batches are split across them, and XLA's CPU options of
      [`CPU_COMPILER_OPTIONS`][jaxwalk.CPU_COMPILER_OPTIONS]
      ([`use_cpu_compiler_options`][]); both kept as they are when JAX's
      backends are already running;
    - compiled programs kept on disk in `cache_dir` (default: the
      `JAXWALK_CACHE_DIR` environment variable, else `~/.cache/jaxwalk`; an empty
      string turns the cache off), every one of them, so that a second run of the
      same walker and options compiles nothing. An unwritable folder turns it off,
      with a warning on the logger `"jaxwalk"`.
      A program compiled for one CPU device is loaded from there for the others
      ([`share_programs_across_devices`][]). Its `traced/` folder keeps the
      one-walker rollouts' and step maps' programs as traced (exported
      StableHLO; the batched rollouts' are traced each run), so that
      a second run does not trace them again either (the environment variable
      `JAXWALK_TRACE_CACHE=0` turns that part off; see
      [`cached_jit`][jaxwalk._sim._programs.cached_jit]);
    - the threads that run the CPU devices' programs: `cpu_threads` (default: the
      `JAXWALK_CPU_THREADS` environment variable, else XLA's own choice, one per
      core); see [`use_cpu_threads`][].

    A value of those environment variables that is not a whole number >= 1
    raises a ValueError that names it, before anything is set.
    """
    for name, v in (("cpu_devices", cpu_devices), ("cpu_threads", cpu_threads)):
        if v is not None and not (isinstance(v, int) and 1 <= v <= max_cpu_count()):
            raise ValueError(f"{name}={v!r}: must be a whole number in 1..{max_cpu_count()} "
                             f"(at most {MAX_PER_CORE} per core of this machine's "
                             f"{os.cpu_count()})")
    n = cpu_devices or _count_from_env("JAXWALK_CPU_DEVICES", "CPU devices") or (
        os.cpu_count() or 1)
    threads = cpu_threads or _count_from_env("JAXWALK_CPU_THREADS", "CPU threads")
    check_xla_flags()
    import jax

    jax.config.update("jax_enable_x64", True)
    if cache_dir is None:
        cache_dir = os.environ.get("JAXWALK_CACHE_DIR",
                                   os.path.join(os.path.expanduser("~"), ".cache", "jaxwalk"))
    if cache_dir:
        from ._io import make_folder

        try:
            make_folder(cache_dir, f"the compile cache {cache_dir!r} cannot be used")
        except OSError as e:  # compile every time, and say so
            import logging

            logging.getLogger("jaxwalk").warning(
                f"jaxwalk: {e}; every program is compiled anew (set JAXWALK_CACHE_DIR "
                "to a writable folder, or to an empty string to turn the cache off)")
        else:
            jax.config.update("jax_compilation_cache_dir", cache_dir)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
            share_programs_across_devices()
    try:
        jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:  # backends already initialised (embedded use): keep them
        return
    use_cpu_compiler_options()
    if threads:
        use_cpu_threads(threads)


def env_number(name: str, default, parse, valid, allowed: str):
    """The number in environment variable `name`, read by `parse` (int, float)
    and accepted by `valid`; `default` where the variable is unset or empty; a
    ValueError naming the variable, its value and what is `allowed` otherwise."""
    value = os.environ.get(name, "").strip()
    if not value:
        return default
    try:
        x = parse(value)
    except ValueError:
        x = None
    if x is None or not valid(x):
        raise ValueError(f"{name}={value!r}: must be {allowed}")
    return x


MAX_PER_CORE = 4
"""Most CPU devices or threads per core: each device holds its own copy of every
program and buffer and each thread its stack, so a count far past the cores
only costs memory (99 999 999 of them fill any machine's)."""


def max_cpu_count() -> int:
    """The most CPU devices or threads `configure` accepts: MAX_PER_CORE per core."""
    return MAX_PER_CORE * (os.cpu_count() or 1)


def _count_from_env(name: str, what: str) -> int:
    """The whole number in 1..[`max_cpu_count`][] in environment variable `name`,
    0 where it is unset or empty ([`env_number`][])."""
    top = max_cpu_count()
    return env_number(name, 0, int, lambda n: 1 <= n <= top,
                      f"a whole number in 1..{top} (the {what}: at most {MAX_PER_CORE} per "
                      f"core of this machine's {os.cpu_count()})")


def check_xla_flags() -> None:
    """A ValueError naming the flag when the `XLA_FLAGS` environment variable
    names one this jaxlib does not know: XLA would end the process with a fatal
    log of its own when its backend starts."""
    for token in os.environ.get("XLA_FLAGS", "").split():
        name = token.lstrip("-").split("=", 1)[0]
        if not token.startswith("--") or not name:
            raise ValueError(f"XLA_FLAGS: {token!r}: not a flag (--name or --name=value)")
        if not _jaxlib_knows(name):
            raise ValueError(f"XLA_FLAGS: {token.split('=', 1)[0]!r}: not a flag this "
                             "jaxlib knows; remove it from XLA_FLAGS")


def use_cpu_threads(n: int) -> bool:
    """Run the CPU devices' programs on `n` threads, where XLA would use one per
    core: call it before any JAX computation (XLA reads the `PJRT_NPROC`
    environment variable, which this sets, when JAX's CPU backend starts; a value
    already there is kept, and False returned).

    A walker's step is a few hundred small operations, which XLA can spread over
    its threads; for one walker, or a few, handing them between cores costs more
    than it gains (a compass or flat-foot rollout runs faster on one thread than
    on two; the kneed walker's, whose step is four times as large, a little
    slower: benchmarks/README.md, "Design measurements"). Where several
    processes share the cores (the test suite's parallel workers), one thread
    each keeps them from taking turns on the same cores."""
    if int(n) < 1:
        raise ValueError(f"cpu_threads={n!r}: must be >= 1")
    if os.environ.get("PJRT_NPROC"):
        return False
    os.environ["PJRT_NPROC"] = str(int(n))
    return True


def use_cpu_compiler_options(options: dict | None = None) -> list[str]:
    """Add `options` (default: [`CPU_COMPILER_OPTIONS`][jaxwalk.CPU_COMPILER_OPTIONS],
    name -> value) to the `XLA_FLAGS`
    environment variable, which XLA reads when JAX's backends start: call it
    before any JAX computation (as [`configure`][] does). An option the variable
    already names keeps its value, and one this jaxlib does not know is left out
    (XLA would stop the program on an unknown flag). JAX's compile cache keys a
    program by `XLA_FLAGS`, so programs compiled with other options are never
    loaded in their place. Returns the flags added."""
    present = os.environ.get("XLA_FLAGS", "")
    options = CPU_COMPILER_OPTIONS if options is None else options
    added = [f"--{k}={v}" for k, v in options.items()
             if k not in present and _jaxlib_knows(k)]
    if added:
        os.environ["XLA_FLAGS"] = " ".join([present, *added]).strip()
    return added


def _jaxlib_knows(flag: str) -> bool:
    """Whether the name of XLA flag `flag` is in jaxlib's compiled libraries, or a
    JAX plugin's (the flag table is there, each name a NUL-ended string; a read of
    the page-cached files takes milliseconds)."""
    import mmap
    import site

    import jaxlib

    name = flag.encode() + b"\0"
    roots = [os.path.dirname(jaxlib.__file__)]
    for sp in [*site.getsitepackages(), os.path.dirname(os.path.dirname(jaxlib.__file__))]:
        roots += glob.glob(os.path.join(sp, "jax_plugins", "*"))
        roots += glob.glob(os.path.join(sp, "jax_cuda*_plugin"))
    for path in {p for r in roots for p in glob.glob(os.path.join(r, "*.so"))}:
        try:
            if os.path.getsize(path) < (1 << 20):
                continue
            with open(path, "rb") as f, mmap.mmap(f.fileno(), 0,
                                                  access=mmap.ACCESS_READ) as m:
                if m.find(name) >= 0:
                    return True
        except (OSError, ValueError):
            continue
    return False


@functools.cache
def host_processor() -> str:
    """The host's processor as the compile cache keys CPU programs by: its
    architecture and, on Linux, its instruction-set features (the `flags` or
    `Features` line of `/proc/cpuinfo`, sorted), elsewhere the processor's name:
    XLA compiles for the host's instruction set, so a program compiled on one
    kind of processor must not be loaded on another."""
    import platform

    features = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip().lower() in ("flags", "features"):
                    features = " ".join(sorted(value.split()))
                    break
    except OSError:
        pass
    return f"{platform.machine()}:{features or platform.processor()}"


def share_programs_across_devices() -> bool:
    """Let one compiled CPU program serve every CPU device, of this process and of
    the other processes of a multi-process run, through the compile cache.

    A batched run compiles its block program once per device it runs on. JAX's
    compile cache keys a program by its device assignment and by a fingerprint of
    the devices it runs on (which, on CPUs, names the process they belong to),
    except on GPUs, where it leaves the assignment out so that one entry serves
    every device. A CPU program is the same machine code for any core of any
    process on the same kind of processor, so jaxwalk leaves both out on CPUs:
    the devices are keyed by their number, their kind, the number of processes
    they span (a program over devices of two processes, with collectives between
    them, stays apart from one over two devices of one process) and the host's
    processor (its architecture and instruction-set features,
    [`host_processor`][jaxwalk._setup.host_processor]: machines of another kind
    that share a cache folder keep their programs apart). The second device, and
    every process of a run on one machine (or on machines of one kind sharing a
    cache folder), then loads what the first compiled (the same executable:
    results are bit for bit those of a compilation of its own) instead of
    compiling it again. Needs the compile cache (see [`configure`][]); returns
    False, changing nothing, when this JAX version keys its cache differently."""
    try:
        from jax._src import cache_key
    except ImportError:  # pragma: no cover - another JAX layout
        return False
    orig = getattr(cache_key, "_hash_serialized_compile_options", None)
    orig_devices = getattr(cache_key, "_hash_accelerator_config", None)
    if orig is None or orig_devices is None:  # pragma: no cover
        return False
    if getattr(orig, "_jaxwalk_shared", False):
        return True
    import inspect

    if "strip_device_assignment" not in inspect.signature(orig).parameters:
        return False  # pragma: no cover

    def hash_options(hash_obj, compile_options, strip_device_assignment=False):
        return orig(hash_obj, compile_options, strip_device_assignment=True)

    def hash_devices(hash_obj, accelerators):
        devices = list(accelerators.flat)
        if not devices or any(d.platform != "cpu" for d in devices):
            return orig_devices(hash_obj, accelerators)
        kinds = sorted({str(d.device_kind) for d in devices})
        processes = len({d.process_index for d in devices})
        hash_obj.update(f"cpu:{len(devices)}:{processes}:{kinds}:{host_processor()}"
                        .encode())

    hash_options._jaxwalk_shared = True
    cache_key._hash_serialized_compile_options = hash_options
    cache_key._hash_accelerator_config = hash_devices
    return True
