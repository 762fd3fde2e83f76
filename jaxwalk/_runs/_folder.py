"""Results folders: who owns one, nothing lost when a run is killed, resume.

A folder of results belongs to one config. Its `run.json` (the manifest) records
that config (merged, as run) and its SHA-256 (canonical JSON), and under `runs`
one entry per result the folder holds, keyed by the result's name (`cellmap`,
`sweep`, `continue_arclength_slope_deg`, `optimize_gradient`, ...): the command,
the options that fix the result, the grid's shape (a cell map), the jaxwalk, JAX,
jaxlib, diffrax and numpy versions, the number of processes, `status`
("running", then "complete") and the files written. Several commands of one
config share its folder (the default `results/CONFIG_NAME`); the results of
another config, or files that no manifest claims, are never replaced unless
the command is given `--force` (which removes the files the old manifest lists,
and nothing else). A path that exists and is not a regular file or folder (a
device, FIFO or socket) is refused always.

While a command writes into a folder it holds the folder's lock, `.lock`, a file
made atomically (hard link of a complete temporary file) that names the process
(host, process id and its start time): a second command into the same folder is
refused while the first runs; a lock left by a process that no longer runs (a
SIGKILL) is taken over, and said so. The lock goes when the command ends.

A long run (`jaxwalk cellmap`, `jaxwalk sweep`) writes its finished work under
`checkpoint/` as it goes: one file per process (`part-P.K.npz`, K the parity of
the chunk, so that the chunk before the last is kept while the last is written),
each carrying the config's hash and the grid's shape. `--resume DIR` reads them
back and carries on from the last chunk that every process finished, and the run
ends with the same results as one that was never stopped. A checkpoint of another
run is refused; an unreadable one (truncated, empty) is named in one line and
the resume falls back to the intact chunk before it. A resume is refused (exit
status 2, one line) when the config, the command's options or the versions
differ from the run's; a fresh run where an unfinished one of the same result
waits is refused too, so that no finished work is thrown away by accident. Every
file is written to a temporary name and renamed.
"""

from __future__ import annotations

import atexit
import contextlib
import glob
import hashlib
import json
import os
import shutil
import socket
import tempfile
import time
import zipfile

import numpy as np

from .. import _io
from .._config import ConfigError

MANIFEST = "run.json"
LOCK = ".lock"
KIND = "jaxwalk.run"
FORMAT = 2

# The files each command writes into its folder (glob patterns; `{key}` is the
# result's name): a folder without a manifest that holds one of these is refused
# unless --force.
OUTPUTS = {
    "cellmap": ("results.npz", "summary.json", "results.nc", "cellmap_*.png", "checkpoint"),
    "sweep": ("{key}.csv", "{key}.json", "{key}.png", "checkpoint"),
    "continue": ("{key}.csv", "{key}.json", "{key}.png"),
    "optimize": ("{key}.csv", "{key}.json"),
}


def _keeps_checkpoints(command) -> bool:
    """Whether `command`'s runs keep checkpoints (in the folder's checkpoint/)."""
    return "checkpoint" in OUTPUTS.get(command, ())


def config_hash(doc: dict) -> str:
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def versions() -> dict:
    import importlib.metadata as md

    out = {}
    for name in ("jaxwalk", "jax", "jaxlib", "diffrax", "numpy"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    return out


def _flat(doc, prefix=""):
    out = {}
    for k, v in doc.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def config_difference(run: dict, now: dict) -> str:
    """One line naming the keys where two documents (configs, options, versions)
    differ."""
    a, b = _flat(run), _flat(now)
    keys = sorted(k for k in set(a) | set(b) if a.get(k, "<unset>") != b.get(k, "<unset>"))
    shown = [f"{_io.short(k)} = {_io.short(repr(b.get(k, '<unset>')))} here, "
             f"{_io.short(repr(a.get(k, '<unset>')))} in the run" for k in keys[:3]]
    more = f" (and {len(keys) - 3} more)" if len(keys) > 3 else ""
    return "; ".join(shown) + more


def read_manifest(folder: str) -> dict | None:
    """The manifest of results folder `folder` (None where it has none); a
    ConfigError naming the file when it is unreadable or not jaxwalk's."""
    path = os.path.join(folder, MANIFEST)
    if not os.path.isfile(path):
        return None
    try:
        with open(path) as f:
            man = json.load(f)
    except (OSError, ValueError, UnicodeDecodeError):
        raise ConfigError(f"{path}: unreadable (not a jaxwalk run manifest)") from None
    if not isinstance(man, dict) or man.get("kind") != KIND:
        raise ConfigError(f"{path}: not a jaxwalk run manifest")
    if man.get("format") != FORMAT or not isinstance(man.get("runs"), dict):
        raise ConfigError(f"{path}: a manifest of another jaxwalk version (format "
                          f"{man.get('format', 1)}, this one reads {FORMAT})")
    return man


# -- the lock ------------------------------------------------------------------

_HELD: list[RunFolder] = []


def _start_time(pid: int) -> str | None:
    """The start time of process `pid` (clock ticks since boot, from /proc), or
    None where the system does not say; with the pid it names one process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _holder_runs(holder: dict) -> bool | None:
    """Whether the process named in a lock still runs (None: on another host,
    unknown)."""
    if holder.get("host") != socket.gethostname():
        return None
    pid = holder.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    started = _start_time(pid)
    return started is None or holder.get("pid_start") in (None, started)


def release_all() -> None:
    """Release the locks this process holds (the command line calls it as it
    ends, and it runs at exit)."""
    for run in list(_HELD):
        run.release()


atexit.register(release_all)


class RunFolder:
    """The results folder `folder` of one result, `key` (default: `command`), of
    command `command` with config document `doc`, the `options` that fix the result
    (a dict) and, for a cell map, the grid's `shape`."""

    def __init__(self, folder: str, command: str, doc: dict, options: dict, *,
                 key: str | None = None, shape=None, log=None):
        self.folder, self.command, self.key = folder, command, key or command
        self.doc, self.options = doc, dict(options)
        self.shape = None if shape is None else [int(s) for s in shape]
        self.sha = config_hash(doc)
        self.ckpt = os.path.join(folder, "checkpoint")
        self.manifest: dict | None = None  # this result's entry, once opened
        self.log = log
        self._lock_id: str | None = None
        self._force_clear: list[str] = []

    # -- the lock -------------------------------------------------------------------

    def lock(self) -> None:
        """Take the folder's lock (making the folder where it is missing); a
        ConfigError naming the holder when a running process has it."""
        _io.make_folder(self.folder, f"output folder {self.folder!r} cannot be created "
                        "or written")
        path = os.path.join(self.folder, LOCK)
        me = {"pid": os.getpid(), "pid_start": _start_time(os.getpid()),
              "host": socket.gethostname(), "command": f"jaxwalk {self.command}",
              "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        fd, tmp = tempfile.mkstemp(prefix=".lock.", dir=self.folder)
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            for _ in range(3):
                try:
                    os.link(tmp, path)  # atomic, and the lock is whole when seen
                except FileExistsError:
                    holder = self._read_lock(path)
                    alive = _holder_runs(holder)
                    if alive is not False:
                        raise ConfigError(self._in_use(path, holder, alive)) from None
                    if self._take_stale(path, holder):
                        continue
                    raise ConfigError(self._in_use(path, holder, True)) from None
                self._lock_id = json.dumps(me, sort_keys=True)
                _HELD.append(self)
                return
            raise ConfigError(f"{path}: the folder's lock changes hands too fast; is "
                              "another run starting there?")
        finally:
            with contextlib.suppress(OSError):
                os.remove(tmp)

    def _read_lock(self, path: str) -> dict:
        try:
            with open(path) as f:
                holder = json.load(f)
            return holder if isinstance(holder, dict) else {}
        except (OSError, ValueError, UnicodeDecodeError):
            return {}

    def _in_use(self, path, holder, alive) -> str:
        who = (f"`{holder.get('command', 'jaxwalk')}` (process {holder.get('pid')} on "
               f"{holder.get('host')}, since {holder.get('since')})")
        if alive is None:
            return (f"{self.folder} is in use by {who}; wait for it to end, or, if that "
                    f"process is gone, remove {path}")
        return f"{self.folder} is in use by {who}; wait for it to end or stop it"

    def _take_stale(self, path, holder) -> bool:
        """Move a dead process's lock aside (a rename, so that two takers cannot
        both remove it) and check that it was that lock; True when it is gone."""
        aside = f"{path}.stale.{os.getpid()}"
        try:
            os.rename(path, aside)
        except FileNotFoundError:
            return True  # gone meanwhile: try again
        if self._read_lock(aside) != holder:  # a live lock taken by mistake: put back
            with contextlib.suppress(OSError):
                os.link(aside, path)
            os.remove(aside)
            return False
        os.remove(aside)
        if self.log:
            self.log(f"{self.folder}: took over the lock of `{holder.get('command')}` "
                     f"(process {holder.get('pid')}, which no longer runs)")
        return True

    def release(self) -> None:
        """Give the lock back (where this object holds it)."""
        if self._lock_id is None:
            return
        path = os.path.join(self.folder, LOCK)
        if json.dumps(self._read_lock(path), sort_keys=True) == self._lock_id:
            with contextlib.suppress(OSError):
                os.remove(path)
        self._lock_id = None
        with contextlib.suppress(ValueError):
            _HELD.remove(self)

    # -- opening ----------------------------------------------------------------

    def _read(self) -> dict | None:
        return read_manifest(self.folder) if os.path.isdir(self.folder) else None

    def check_resume(self) -> dict:
        """Validate `--resume` (read only, the same on every process): the folder
        holds this result's run, with the same config, options and versions."""
        where = self.folder
        if not os.path.isdir(where):
            raise ConfigError(f"--resume {where}: no such folder")
        man = self._read()
        if man is None:
            raise ConfigError(f"--resume {where}: not a jaxwalk results folder (no {MANIFEST})")
        entry = man["runs"].get(self.key)
        if entry is None:
            held = ", ".join(f"`jaxwalk {e.get('command')}`" for e in man["runs"].values())
            raise ConfigError(f"--resume {where}: holds no `jaxwalk {self.command}` run "
                              f"(it holds {held or 'none'})")
        if man.get("config_sha256") != self.sha:
            raise ConfigError(f"--resume {where}: the config differs from the run's: "
                              + config_difference(man.get("config") or {}, self.doc))
        if entry.get("options") != self.options:
            raise ConfigError(f"--resume {where}: the options differ from the run's: "
                              + config_difference(entry.get("options") or {}, self.options))
        if entry.get("grid_shape") != self.shape:
            raise ConfigError(f"--resume {where}: the grid's shape {self.shape} differs "
                              f"from the run's {entry.get('grid_shape')}")
        now = versions()
        if entry.get("versions") != now:
            raise ConfigError(f"--resume {where}: made by other versions ("
                              + config_difference(entry.get("versions") or {}, now)
                              + "); its results would not match; start a fresh run")
        self.check_checkpoints()
        self.manifest = entry
        return entry

    def check_checkpoints(self) -> None:
        """A ConfigError naming the first checkpoint in the folder that another run
        wrote (another config, grid or result); unreadable ones are left to
        [`load_parts`][] and [`load_records`][] (which pass over them)."""
        for pattern in ("part-*.npz", "record-*.json"):
            for path in sorted(glob.glob(os.path.join(glob.escape(self.ckpt), pattern))):
                try:
                    if path.endswith(".npz"):
                        with np.load(path, allow_pickle=False) as f:
                            meta = json.loads(str(f["meta_json"]))
                    else:
                        with open(path) as f:
                            meta = json.load(f)
                except Exception:  # noqa: BLE001 - unreadable: the loaders say so
                    continue
                why = self._foreign(path, meta if isinstance(meta, dict) else {})
                if why:
                    raise ConfigError(why)

    def _claimed(self) -> list[str]:
        """The files of this command's kind in the folder."""
        found = []
        for pat in OUTPUTS.get(self.command, ()):
            found += glob.glob(os.path.join(glob.escape(self.folder),
                                            pat.format(key=glob.escape(self.key))))
        return sorted(os.path.basename(f) for f in found)

    def check_fresh(self, force: bool = False) -> None:
        """A fresh run may not replace another config's results, files that no
        manifest claims, or an unfinished run of the same result (read only);
        with `force` the first two are allowed (and cleared by `begin`)."""
        _io.check_output_path(self.folder)
        if os.path.exists(self.folder) and not os.path.isdir(self.folder):
            raise ConfigError(f"--out {self.folder}: is a file, not a folder; give a folder")
        man = self._read()
        again = "give another --out, or --force to replace them"
        self._force_clear = []
        if man is None:
            stray = self._claimed()
            if stray and not force:
                raise ConfigError(f"{self.folder} holds {', '.join(stray[:4])} but no "
                                  f"{MANIFEST} (not written by this jaxwalk); {again}")
            self._force_clear = stray
            return
        entries = man["runs"]
        if man.get("config_sha256") != self.sha:
            if not force:
                held = ", ".join(sorted({f"`jaxwalk {e.get('command')}`"
                                         for e in entries.values()})) or "a"
                raise ConfigError(
                    f"{self.folder} holds the {held} results of another config ("
                    + config_difference(man.get("config") or {}, self.doc) + f"); {again}")
            self._force_clear = [f for e in entries.values() for f in e.get("files", [])]
            self._force_clear += [MANIFEST, "checkpoint"]
            return
        entry = entries.get(self.key)
        if entry is not None and entry.get("status") != "complete" and not force:
            lock = os.path.join(self.folder, LOCK)
            holder = self._read_lock(lock) if os.path.exists(lock) else None
            stale = ""
            if holder and _holder_runs(holder) is False:
                stale = (f" (its process {holder.get('pid')} no longer runs: a stale lock, "
                         f"{lock}, that the resume takes over)")
            raise ConfigError(f"{self.folder} holds an unfinished `jaxwalk "
                              f"{entry.get('command')}` run{stale}; continue it with "
                              f"--resume {self.folder}, or give --force to start over")
        if _keeps_checkpoints(self.command) and not force:
            for key, other in entries.items():
                if (key != self.key and other.get("status") != "complete"
                        and _keeps_checkpoints(other.get("command"))):
                    raise ConfigError(
                        f"{self.folder} holds an unfinished `jaxwalk {other.get('command')}` "
                        "run, whose checkpoints this run would replace; continue it with "
                        f"--resume {self.folder} first, give another --out, or --force")

    def clean(self) -> None:
        """Remove the temporary files of writes that a killed run left behind."""
        for d in (self.folder, self.ckpt):
            for path in glob.glob(os.path.join(glob.escape(d), ".*.part")):
                with contextlib.suppress(OSError):
                    os.remove(path)

    def begin(self, processes: int, write: bool = True, record: bool = True) -> None:
        """Record this result's fresh run in the manifest and clear its old
        checkpoints (`write`: process 0; the others only hold the entry). A result
        that cannot be resumed (`record` False) enters the manifest when it is
        complete, so that a run that fails leaves nothing behind."""
        entry = {
            "command": self.command, "status": "running", "options": self.options,
            "grid_shape": self.shape, "versions": versions(), "processes": processes,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        self.manifest = entry
        if not write:
            return
        os.makedirs(self.folder, exist_ok=True)
        for name in self._force_clear:  # --force: what the old manifest listed
            path = os.path.join(self.folder, name)
            if os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    os.remove(path)
        self._drop_checkpoints()
        if record:
            self._update(entry)

    def _update(self, entry: dict) -> None:
        man = self._read()
        if man is None or man.get("config_sha256") != self.sha:
            man = {"kind": KIND, "format": FORMAT, "config_sha256": self.sha,
                   "config": self.doc, "runs": {}}
        man["runs"][self.key] = entry
        _io.write_json(os.path.join(self.folder, MANIFEST), man)

    def complete(self, files: list[str]) -> None:
        """Mark the result complete, list its files and drop its checkpoints
        (process 0)."""
        entry = dict(self.manifest or {})
        entry.update(status="complete", finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                     files=sorted(os.path.relpath(f, self.folder) for f in files))
        self.manifest = entry
        self._update(entry)
        self._drop_checkpoints()

    def _drop_checkpoints(self) -> None:
        """Remove this command's checkpoints (a run that keeps them) and the
        temporary files of killed writes."""
        if _keeps_checkpoints(self.command):
            shutil.rmtree(self.ckpt, ignore_errors=True)
        self.clean()

    # -- checkpoints ----------------------------------------------------------------

    def _identity(self) -> dict:
        return {"config_sha256": self.sha, "grid_shape": self.shape, "result": self.key}

    def _foreign(self, path: str, meta: dict) -> str | None:
        """Why the checkpoint at `path` is not of this run (None: it is)."""
        for k, v in self._identity().items():
            if meta.get(k) != v:
                return (f"{path}: a checkpoint of another run ({k} {_io.short(meta.get(k))}, "
                        f"this run's {_io.short(v)}); remove it, or the folder's checkpoint/, "
                        "to resume from what is left")
        return None

    def save_part(self, process: int, chunk: int, arrays: dict, meta: dict) -> None:
        """This process's checkpoint after `chunk` (atomic; keeps the one before)."""
        os.makedirs(self.ckpt, exist_ok=True)
        path = os.path.join(self.ckpt, f"part-{process}.{chunk % 2}.npz")
        _io.write_npz(path, arrays, meta={**meta, **self._identity(), "process": process,
                                          "chunk": chunk})

    def _scan_part(self, path: str) -> dict | None:
        """The meta of a checkpoint part whose every byte reads back (zip CRCs);
        None, said in one line, for one that does not (truncated, empty)."""
        try:
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
                if bad is not None:
                    raise ValueError(f"{bad} fails its checksum")
            with np.load(path, allow_pickle=False) as f:
                meta = json.loads(str(f["meta_json"]))
            for k in ("processes", "process", "chunk"):
                int(meta[k])
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError) as e:
            if self.log:
                self.log(f"{path}: an unreadable checkpoint ({_io.short(str(e), 120)}); "
                         "resuming from an older one if there is one")
            return None
        return meta

    def load_parts(self) -> tuple[int, list[dict]] | None:
        """(chunk, parts) of the last chunk that every process of the run finished:
        each part a dict of its arrays plus `meta`; None when nothing was saved."""
        files = sorted(glob.glob(os.path.join(glob.escape(self.ckpt), "part-*.npz")))
        if not files:
            return None
        # grouped by the process count that wrote them (a run resumed with another
        # count leaves the old files until its own supersede them)
        groups: dict[int, dict[int, dict[int, str]]] = {}
        for path in files:
            meta = self._scan_part(path)
            if meta is None:
                continue
            why = self._foreign(path, meta)
            if why:
                raise ConfigError(why)
            found = groups.setdefault(int(meta["processes"]), {})
            found.setdefault(int(meta["process"]), {})[int(meta["chunk"])] = path
        best = None
        for n_proc, found in groups.items():
            if sorted(found) != list(range(n_proc)):
                continue  # not every process of that run saved
            common = set.intersection(*(set(c) for c in found.values()))
            if common and (best is None or max(common) > best[1]):
                best = (n_proc, max(common))
        if best is None:
            if not groups:
                return None  # nothing readable: from the grid
            raise ConfigError(f"{self.ckpt}: no chunk that every process of the run saved; "
                              "is the folder shared by every process?")
        n_proc, chunk = best
        found = groups[n_proc]
        parts = []
        for p in range(n_proc):
            with np.load(found[p][chunk]) as f:
                part = {k: f[k] for k in f.files if k != "meta_json"}
                part["meta"] = json.loads(str(f["meta_json"]))
            parts.append(part)
        return chunk, parts

    def save_record(self, process: int, record: dict) -> None:
        """This process's record of finished work (JSON, atomic)."""
        os.makedirs(self.ckpt, exist_ok=True)
        _io.write_json(os.path.join(self.ckpt, f"record-{process}.json"),
                       {**record, **self._identity()})

    def load_records(self) -> list[dict]:
        """Every process's record of finished work (none: an empty list); one
        that does not read back is said in one line and left out (its values are
        solved again)."""
        out = []
        for path in sorted(glob.glob(os.path.join(glob.escape(self.ckpt), "record-*.json"))):
            try:
                with open(path) as f:
                    rec = json.load(f)
                if not isinstance(rec, dict) or not isinstance(rec.get("points"), dict):
                    raise ValueError("not a record of finished values")
            except (OSError, ValueError, UnicodeDecodeError) as e:
                if self.log:
                    self.log(f"{path}: an unreadable checkpoint ({_io.short(str(e), 120)});"
                             " its values are solved again")
                continue
            why = self._foreign(path, rec)
            if why:
                raise ConfigError(why)
            out.append(rec)
        return out


def _owner(path: str) -> dict | None:
    """The manifest entry of the results folder beside `path` that lists it."""
    folder = os.path.dirname(os.path.abspath(path))
    try:
        man = read_manifest(folder)
    except ConfigError:
        return None
    for entry in (man or {}).get("runs", {}).values():
        if os.path.basename(path) in entry.get("files", []):
            return entry
    return None


def check_replace(path: str, *, kind: str, doc: dict | None = None,
                  suffixes: tuple[str, ...] = (), force: bool = False) -> None:
    """Before a command writes the file `path`: a ConfigError (or OSError) in one
    line when it would replace what is not its own, unless `force`: a file that a
    results folder's manifest lists, a jaxwalk .npz of another kind (`kind`, the
    `meta_json` kind) or of another config than `doc`, or any other file whose
    name does not end in one of `suffixes` (a picture's, which is drawn again).
    Paths that are not regular files or folders are refused in every case."""
    _io.check_output_path(path)
    if force or not os.path.isfile(path):
        return
    again = "give another --out, or --force to replace it"
    owner = _owner(path)
    if owner is not None:
        raise ConfigError(f"--out {path}: a file of the `jaxwalk {owner.get('command')}` "
                          f"results in {os.path.dirname(path) or '.'}; {again}")
    if suffixes and path.lower().endswith(suffixes):
        return  # a picture: drawn again
    if path.endswith(".npz"):
        try:
            with np.load(path, allow_pickle=False) as f:
                meta = json.loads(str(f["meta_json"])) if "meta_json" in f.files else {}
        except Exception:  # noqa: BLE001 - whatever it is, it is not ours to replace
            meta = {}
        if meta.get("kind") != kind:
            held = meta.get("kind") or "a file not made by jaxwalk"
            raise ConfigError(f"--out {path}: holds {held}, not {kind} results; {again}")
        if doc is not None and config_hash(meta.get("config") or {}) != config_hash(doc):
            raise ConfigError(f"--out {path}: holds the results of another config ("
                              + config_difference(meta.get("config") or {}, doc)
                              + f"); {again}")
    else:
        raise ConfigError(f"--out {path}: exists and is not a jaxwalk file; {again}")
