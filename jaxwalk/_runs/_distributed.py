"""Runs over several processes (and machines) on JAX's multi-controller runtime.

Every process runs the same command; `jax.distributed` connects them through a
coordinator (process 0 serves it at `HOST:PORT`). The cells are dealt out to the
processes in proportion to their local devices, interleaved so that every
process gets cells from all over the grid; each process runs its cells on its
own devices, and the per-cell results are gathered with JAX's collectives (gloo
on CPUs) onto every process. A cell's result does not depend on the block or the
process it ran in, so the gathered result is identical to a single-process run.
Process 0 writes the results files.

A watchdog thread in every process posts a heartbeat to the coordinator's
key-value store each second and reads the others'; when a process has posted
nothing for `stall_s` seconds (it died, was killed, or its machine went away) or
the coordinator cannot be reached, the watchdog prints one line saying which
and ends its own process with status 3, so that no process waits forever on a
collective that will not complete.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import threading
import time

import numpy as np

EXIT_LOST_PEER = 3
ENV = ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")


class ClusterError(ValueError):
    """A bad multi-process setting (a one-line message)."""


class LostPeer(RuntimeError):
    """Another process of the run stopped while this one waited on it."""


def _lost(e: BaseException) -> LostPeer:
    first = (str(e).strip().splitlines() or [type(e).__name__])[0]
    return LostPeer(f"process {process_index()}: another process of the run stopped while "
                    f"this one waited on it ({first[:160]}); stopping this one")


@dataclasses.dataclass(frozen=True)
class Cluster:
    """Where this process stands in a multi-process run. `coordinator` is
    `HOST:PORT`, or None to let JAX read its cluster (SLURM, Open MPI)."""

    coordinator: str | None
    num_processes: int | None
    process_id: int | None


def _parse_int(text, what):
    try:
        return int(str(text).strip())
    except ValueError:
        raise ClusterError(f"{what} = {text!r}: must be an integer") from None


def parse_address(text: str) -> str:
    """Check `HOST:PORT` (`[v6addr]:PORT` for IPv6); returns it unchanged."""
    m = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.\-_]*):(\d{1,5})", text or "")
    if not m or not 1 <= int(m.group(2)) <= 65535:
        raise ClusterError(f"coordinator address {text!r}: must be HOST:PORT with a port "
                           "in 1..65535 (e.g. 127.0.0.1:7171 or node01:7171), or 'auto'")
    return text


def cluster_from(coordinator=None, num_processes=None, process_id=None,
                 environ=None) -> Cluster | None:
    """The multi-process setting of a command: the flags, else JAX's environment
    variables (JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID); None
    for a single-process run. `coordinator = "auto"` leaves address, count and id
    to JAX's cluster detection (SLURM, Open MPI). Raises ClusterError."""
    env = os.environ if environ is None else environ
    coordinator = coordinator if coordinator is not None else env.get(ENV[0]) or None
    if num_processes is None and env.get(ENV[1]):
        num_processes = _parse_int(env[ENV[1]], ENV[1])
    if process_id is None and env.get(ENV[2]):
        process_id = _parse_int(env[ENV[2]], ENV[2])
    if coordinator is None and num_processes is None and process_id is None:
        return None
    if coordinator == "auto":
        if num_processes is not None or process_id is not None:
            raise ClusterError("--coordinator auto: the cluster gives the process count "
                               "and id; drop --num-processes and --process-id")
        return Cluster(None, None, None)
    if coordinator is None:
        raise ClusterError("a multi-process run needs --coordinator HOST:PORT (or "
                           "JAX_COORDINATOR_ADDRESS)")
    parse_address(coordinator)
    if num_processes is None or process_id is None:
        raise ClusterError("--coordinator needs --num-processes N and --process-id I (or "
                           "JAX_NUM_PROCESSES and JAX_PROCESS_ID)")
    if num_processes < 1:
        raise ClusterError(f"--num-processes = {num_processes}: must be >= 1")
    if not 0 <= process_id < num_processes:
        raise ClusterError(f"--process-id = {process_id}: must be in 0..{num_processes - 1} "
                           f"for --num-processes {num_processes}")
    return Cluster(coordinator, num_processes, process_id)


_STATE = {"watchdog": None}


def start(cluster: Cluster, *, init_timeout_s: int = 120, stall_s: float = 30.0) -> None:
    """Join the run (`jax.distributed.initialize`, CPU collectives over gloo) and
    start the watchdog. Call before any other JAX work."""
    import jax

    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except Exception:  # noqa: BLE001 - a jaxlib without gloo: GPU-only collectives
        pass
    kwargs = {}
    if cluster.coordinator is not None:
        _reach(cluster, init_timeout_s)
        kwargs = {"coordinator_address": cluster.coordinator,
                  "num_processes": cluster.num_processes, "process_id": cluster.process_id}
    _native_stdout_to_stderr()
    try:
        # JAX's own heartbeat is kept well above the watchdog's, so that a lost
        # process is reported by the watchdog's line rather than by an abort.
        jax.distributed.initialize(**kwargs, initialization_timeout=int(init_timeout_s),
                                   heartbeat_timeout_seconds=int(max(100, 4 * stall_s)))
    except Exception as e:  # noqa: BLE001 - every failure to connect is one line
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        where = cluster.coordinator or "the cluster's coordinator"
        raise ConnectionError(f"could not join the run at {where}: {msg}") from None
    dog = _Watchdog(stall_s)
    dog.start()
    _STATE["watchdog"] = dog


def _reach(cluster: Cluster, timeout_s: float) -> None:
    """Fail with one line (not JAX's abort) when process 0 cannot bind the
    coordinator's port, or another process cannot reach it within `timeout_s`."""
    import socket

    host, _, port = cluster.coordinator.rpartition(":")
    host, port = host.strip("[]"), int(port)
    print(f"jaxwalk: process {cluster.process_id} of {cluster.num_processes}: joining the "
          f"run at {cluster.coordinator} (waiting up to {timeout_s:g} s for the others)",
          file=sys.stderr, flush=True)
    if cluster.process_id == 0:
        try:
            with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(("::" if ":" in host else "", port))
        except OSError as e:
            raise ConnectionError(f"process 0 cannot serve the coordinator on port {port}: "
                                  f"{e.strerror or e}") from None
        return
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, port), timeout=2.0):
                return
        except OSError as e:
            if time.monotonic() > deadline:
                raise ConnectionError(f"no coordinator at {cluster.coordinator} after "
                                      f"{timeout_s:g} s ({e.strerror or e}); is process 0 "
                                      "running, and is the address right?") from None
            time.sleep(0.5)


def active() -> bool:
    return _STATE["watchdog"] is not None


def process_index() -> int:
    import jax

    return jax.process_index() if active() else 0


def process_count() -> int:
    import jax

    return jax.process_count() if active() else 1


def _client():
    from jax._src import distributed

    return distributed.global_state.client


class _Watchdog(threading.Thread):
    def __init__(self, stall_s):
        super().__init__(name="jaxwalk-watchdog", daemon=True)
        import jax

        self.stall_s = float(stall_s)
        self.me, self.n = jax.process_index(), jax.process_count()
        self.stop = threading.Event()

    def run(self):
        client = _client()
        beat = 0
        seen = {p: (None, time.monotonic()) for p in range(self.n) if p != self.me}
        while not self.stop.wait(1.0):
            beat += 1
            try:
                client.key_value_set(f"jaxwalk/alive/{self.me}", str(beat),
                                     allow_overwrite=True)
                now = time.monotonic()
                for p, (last, since) in list(seen.items()):
                    try:
                        value = client.key_value_try_get(f"jaxwalk/alive/{p}")
                    except Exception:  # noqa: BLE001 - not posted yet
                        value = None
                    if value == "done":
                        seen.pop(p)
                    elif value != last:
                        seen[p] = (value, now)
                    elif now - since > self.stall_s and not self.stop.is_set():
                        self._fail(f"process {p} of {self.n} has stopped (no heartbeat for "
                                   f"{self.stall_s:g} s: it died, was killed or lost its "
                                   "network); stopping this one")
            except Exception as e:  # noqa: BLE001 - the coordinator is gone
                if not self.stop.is_set():
                    self._fail(f"lost the coordinator (process 0) of the run ({type(e).__name__}"
                               "): it died, was killed or lost its network; stopping this one")

    def _fail(self, msg):
        print(f"jaxwalk: error: process {self.me}: {msg}", file=sys.stderr, flush=True)
        os._exit(EXIT_LOST_PEER)


def finish() -> None:
    """Leave the run: all processes meet at a barrier, then shut down."""
    import jax

    dog = _STATE["watchdog"]
    if dog is None:
        return
    barrier("finish")
    dog.stop.set()
    try:
        _client().key_value_set(f"jaxwalk/alive/{dog.me}", "done", allow_overwrite=True)
    except Exception:  # noqa: BLE001
        pass
    _STATE["watchdog"] = None
    jax.distributed.shutdown()


def abandon() -> None:
    """Stop the watchdog without meeting the others (this process failed)."""
    dog = _STATE["watchdog"]
    if dog is not None:
        dog.stop.set()
        _STATE["watchdog"] = None


def barrier(name: str, timeout_s: float = 600.0) -> None:
    """All processes meet here (no-op in a single-process run)."""
    if active():
        try:
            _client().wait_at_barrier(f"jaxwalk/{name}", int(timeout_s * 1000))
        except Exception as e:  # noqa: BLE001 - a barrier fails only on a lost process
            raise _lost(e) from None


def exchange(obj) -> list:
    """Every process's JSON-able `obj`, in process order, on every process."""
    import json

    if not active():
        return [obj]
    me, n = process_index(), process_count()
    key = f"jaxwalk/exchange/{_STATE.setdefault('exchanges', 0)}"
    _STATE["exchanges"] += 1
    try:
        _client().key_value_set(f"{key}/{me}", json.dumps(obj))
        # no timeout of its own: the watchdog ends a wait on a process that died
        return [json.loads(_client().blocking_key_value_get(f"{key}/{p}", 2**31 - 1))
                for p in range(n)]
    except Exception as e:  # noqa: BLE001
        raise _lost(e) from None


def allgather(tree):
    """Every process's `tree` of numpy arrays (same shapes everywhere), stacked
    along a new leading process axis, on every process."""
    import jax

    if not active():
        return jax.tree.map(lambda a: np.asarray(a)[None], tree)
    from jax.experimental import multihost_utils

    try:
        out = jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=False))
    except Exception as e:  # noqa: BLE001 - a collective fails only on a lost process
        raise _lost(e) from None
    return out


def _native_stdout_to_stderr() -> None:
    """Send what native code prints on file descriptor 1 (gloo announces its
    connections there, from its own threads) to stderr, and keep Python's
    `sys.stdout` on the real stdout: stdout stays the command's result."""
    sys.stdout.flush()
    real = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = os.fdopen(real, "w", buffering=1, encoding=sys.stdout.encoding or "utf-8")


def local_devices_all() -> list[int]:
    """The number of local devices of every process."""
    import jax

    return [int(v) for v in allgather(np.array([len(jax.local_devices())]))[:, 0]]


def deal(n: int, weights: list[int]) -> list[np.ndarray]:
    """Cell indices 0..n-1 dealt to processes in proportion to `weights`,
    interleaved (process p takes weights[p] cells of every sum(weights))."""
    pattern = np.repeat(np.arange(len(weights)), weights)
    owner = pattern[np.arange(n) % len(pattern)]
    return [np.flatnonzero(owner == p) for p in range(len(weights))]


def gather_cells(tree, mine: np.ndarray, shares: list[np.ndarray], n: int):
    """The full per-cell `tree` (leading axis n) from every process's rows `mine`
    of it (this process's share; `shares` every process's)."""
    import jax

    if not active():
        return tree
    width = max(len(s) for s in shares)

    def pad(a):
        a = np.asarray(a)
        extra = width - a.shape[0]
        if extra == 0:
            return a
        fill = np.zeros((extra,) + a.shape[1:], a.dtype)
        return np.concatenate([a, fill], 0)

    stacked = allgather(jax.tree.map(pad, tree))

    def place(a):
        out = np.zeros((n,) + a.shape[2:], a.dtype)
        for p, rows in enumerate(shares):
            out[rows] = a[p, : len(rows)]
        return out

    return jax.tree.map(place, stacked)
