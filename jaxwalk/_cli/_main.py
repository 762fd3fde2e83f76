"""`main`: the command's process around a command (set-up, signals, exit status)."""

from __future__ import annotations

import sys

from ._commands import EXIT_USAGE, LOADED, cmd_keys, log, precheck
from ._parser import build_parser


class _CompileLog:
    """What XLA compiled during one command (from JAX's monitoring events): the
    programs compiled and their seconds, and those loaded from the compile cache."""

    listening = False
    compiled = loaded = 0
    compile_s = 0.0

    @classmethod
    def start(cls):
        import jax

        if not cls.listening:
            def on_duration(event, secs, **_):
                if event == "/jax/core/compile/backend_compile_duration":
                    cls.compiled += 1
                    cls.compile_s += secs
                elif event == "/jax/compilation_cache/cache_retrieval_time_sec":
                    # a hit: counted above as a compilation, lasting its retrieval
                    cls.compiled -= 1
                    cls.loaded += 1
                    cls.compile_s -= secs

            jax.monitoring.register_event_duration_secs_listener(on_duration)
            cls.listening = True
        cls.compiled = cls.loaded = 0
        cls.compile_s = 0.0
        from .._sim._programs import COUNTS

        COUNTS.update(read=0, written=0)

    @classmethod
    def line(cls) -> str:
        from .._sim._programs import COUNTS

        traced = ""
        if COUNTS["read"] or COUNTS["written"]:
            traced = (f" ({COUNTS['read']} traced program(s) read from its traced/ "
                      f"folder, {COUNTS['written']} written)")
        return (f"the whole command compiled {cls.compiled} program(s) in "
                f"{max(cls.compile_s, 0.0):.1f} s and loaded {cls.loaded} from the compile "
                f"cache{traced}")


def _on_sigint(signum, frame):
    from .._io import INTERRUPT

    INTERRUPT.set()
    raise KeyboardInterrupt


def _join(args) -> int:
    """Join a multi-process run when the command asks for one (before any other
    JAX work); returns 0, or the exit status of a failure (printed)."""
    from .._runs import _distributed as dist

    if not hasattr(args, "coordinator"):
        return 0  # a single-process command
    try:
        cluster = dist.cluster_from(args.coordinator, args.num_processes, args.process_id)
    except dist.ClusterError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    if cluster is None:
        return 0
    try:
        join_s = _seconds_from_env("JAXWALK_JOIN_TIMEOUT", 120.0)
        stall_s = _seconds_from_env("JAXWALK_STALL_TIMEOUT", 30.0)
    except ValueError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    try:
        dist.start(cluster, init_timeout_s=join_s, stall_s=stall_s)
    except ConnectionError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return dist.EXIT_LOST_PEER
    return 0


def _seconds_from_env(name: str, default: float) -> float:
    """The positive number of seconds in environment variable `name` (`default`
    where it is unset or empty; [`env_number`][jaxwalk._setup.env_number])."""
    import math

    from .._setup import env_number

    return env_number(name, default, float, lambda x: x > 0 and math.isfinite(x),
                      "a number of seconds > 0")


def _reader_gone() -> int:
    """stdout's reader left (`jaxwalk keys kneed | head`): nothing more to say,
    and nothing for Python to fail on when it flushes stdout at exit."""
    import os

    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def main(argv=None) -> int:
    """The `jaxwalk` command as a function: `jaxwalk.main(["cellmap", "compass",
    "--no-plot"])` runs as that command line would, in this process, and returns
    its exit status (0 done, 2 a usage or config error, 130 interrupted); `argv`
    None reads `sys.argv`. `--help`, `--version` and an unknown option raise
    `SystemExit`, as argparse does. JAX is set up by
    [`configure`][jaxwalk.configure] the first time."""
    import os
    import signal
    import threading

    args = build_parser().parse_args(argv)
    from .._config import ConfigError

    LOADED.clear()
    try:
        precheck(args)  # before JAX: a bad config answers at once
        if args.func is cmd_keys:
            return cmd_keys(args)  # needs no JAX at all
    except BrokenPipeError:
        return _reader_gone()
    except (ConfigError, OSError) as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    from .._setup import configure

    try:
        configure()
    except ValueError as e:  # JAXWALK_CPU_DEVICES or JAXWALK_CPU_THREADS
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    status = _join(args)
    if status:
        return status
    # After the backend is up (it may install handlers of its own).
    import jax

    jax.devices()
    from .._io import INTERRUPT
    from .._runs import _distributed as dist

    INTERRUPT.clear()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, _on_sigint)
    status = 1
    _CompileLog.start()
    try:
        done = args.func(args)
        log(_CompileLog.line())
        dist.finish()
        return done
    except ConfigError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        status = EXIT_USAGE
    except BrokenPipeError:
        status = _reader_gone()
    except OSError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        status = EXIT_USAGE
    except KeyboardInterrupt:
        print("jaxwalk: interrupted", file=sys.stderr)
        status = 130
    except dist.LostPeer as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        status = dist.EXIT_LOST_PEER
    except Exception:
        if not dist.active():
            raise
        import traceback

        traceback.print_exc()  # then leave at once, below
        status = 1
    finally:
        from .._runs._folder import release_all

        release_all()  # the results folders' locks
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        if dist.active():
            # This process failed: leave at once (JAX's shutdown would wait for the
            # others); their watchdogs report it.
            dist.abandon()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
    return status


if __name__ == "__main__":
    sys.exit(main())
