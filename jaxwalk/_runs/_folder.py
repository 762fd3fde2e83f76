"""Results folders that survive a killed run: a manifest, checkpoints, resume.

A long run (`jaxwalk cellmap`, `jaxwalk sweep`) writes `run.json` into its
results folder first: the command, the merged config it runs, the SHA-256 of
that config (canonical JSON), the jaxwalk, JAX, jaxlib, diffrax and numpy
versions, the number of processes and `status` ("running", then "complete").
As it goes it writes its finished work under `checkpoint/`: one file per process
(`part-P.K.npz`, K the parity of the chunk, so that the chunk before the last is
kept while the last is written). `--resume DIR` reads them back and carries on
from the last chunk that every process finished, and the run ends with the same
results as one that was never stopped. A resume is refused (exit status 2, one
line) when the config, the command's options or the versions differ from the
run's; a fresh run into a folder that holds an unfinished run is refused too, so
that no finished work is thrown away by accident. Every file is written to a
temporary name and renamed.
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import os
import shutil
import time

import numpy as np

from .. import _io
from .._config import ConfigError

MANIFEST = "run.json"
KIND = "jaxwalk.run"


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
    shown = [f"{k} = {b.get(k, '<unset>')!r} here, {a.get(k, '<unset>')!r} in the run"
             for k in keys[:3]]
    more = f" (and {len(keys) - 3} more)" if len(keys) > 3 else ""
    return "; ".join(shown) + more


def read_manifest(folder: str) -> dict | None:
    path = os.path.join(folder, MANIFEST)
    if not os.path.isfile(path):
        return None
    try:
        with open(path) as f:
            man = json.load(f)
    except (OSError, ValueError):
        raise ConfigError(f"{path}: unreadable (not a jaxwalk run manifest)") from None
    if not isinstance(man, dict) or man.get("kind") != KIND:
        raise ConfigError(f"{path}: not a jaxwalk run manifest")
    return man


class RunFolder:
    """The results folder of one run of `command` with config document `doc` and
    command options `options` (a dict of what else fixes the result)."""

    def __init__(self, folder: str, command: str, doc: dict, options: dict):
        self.folder, self.command = folder, command
        self.doc, self.options = doc, dict(options)
        self.ckpt = os.path.join(folder, "checkpoint")
        self.manifest: dict | None = None

    # -- opening ----------------------------------------------------------------

    def check_resume(self) -> dict:
        """Validate `--resume` (read only, the same on every process): the folder
        is this command's run, with the same config, options and versions."""
        where = self.folder
        if not os.path.isdir(where):
            raise ConfigError(f"--resume {where}: no such folder")
        man = read_manifest(where)
        if man is None:
            raise ConfigError(f"--resume {where}: not a jaxwalk results folder (no {MANIFEST})")
        if man.get("command") != self.command:
            raise ConfigError(f"--resume {where}: holds a `jaxwalk {man.get('command')}` run, "
                              f"not `jaxwalk {self.command}`")
        if man.get("config_sha256") != config_hash(self.doc):
            raise ConfigError(f"--resume {where}: the config differs from the run's: "
                              + config_difference(man.get("config") or {}, self.doc))
        if man.get("options") != self.options:
            raise ConfigError(f"--resume {where}: the options differ from the run's: "
                              + config_difference(man.get("options") or {}, self.options))
        now = versions()
        if man.get("versions") != now:
            raise ConfigError(f"--resume {where}: made by other versions ("
                              + config_difference(man.get("versions") or {}, now)
                              + "); its results would not match; start a fresh run")
        self.manifest = man
        return man

    def check_fresh(self) -> None:
        """A fresh run may not overwrite an unfinished one (read only)."""
        man = read_manifest(self.folder) if os.path.isdir(self.folder) else None
        if man is not None and man.get("status") != "complete":
            raise ConfigError(f"{self.folder} holds an unfinished `jaxwalk {man.get('command')}` "
                              f"run; continue it with --resume {self.folder}, or remove the "
                              "folder to start over")

    def clean(self) -> None:
        """Remove the temporary files of writes that a killed run left behind."""
        for d in (self.folder, self.ckpt):
            for path in glob.glob(os.path.join(d, ".*.part")):
                with contextlib.suppress(OSError):
                    os.remove(path)

    def begin(self, processes: int, write: bool = True) -> None:
        """Write the manifest of a fresh run and clear old checkpoints (`write`:
        process 0; the others only hold the manifest)."""
        if write:
            os.makedirs(self.folder, exist_ok=True)
            shutil.rmtree(self.ckpt, ignore_errors=True)
            self.clean()
        self.manifest = {
            "kind": KIND, "command": self.command, "status": "running",
            "config_sha256": config_hash(self.doc), "config": self.doc,
            "options": self.options, "versions": versions(), "processes": processes,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        if write:
            _io.write_json(os.path.join(self.folder, MANIFEST), self.manifest)

    def complete(self, files: list[str]) -> None:
        """Mark the run complete and drop its checkpoints (process 0)."""
        man = dict(self.manifest or read_manifest(self.folder) or {})
        man.update(status="complete", finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   files=sorted(os.path.relpath(f, self.folder) for f in files))
        _io.write_json(os.path.join(self.folder, MANIFEST), man)
        shutil.rmtree(self.ckpt, ignore_errors=True)
        self.clean()

    # -- checkpoints ----------------------------------------------------------------

    def save_part(self, process: int, chunk: int, arrays: dict, meta: dict) -> None:
        """This process's checkpoint after `chunk` (atomic; keeps the one before)."""
        os.makedirs(self.ckpt, exist_ok=True)
        path = os.path.join(self.ckpt, f"part-{process}.{chunk % 2}.npz")
        _io.write_npz(path, arrays, meta={**meta, "process": process, "chunk": chunk})

    def load_parts(self) -> tuple[int, list[dict]] | None:
        """(chunk, parts) of the last chunk that every process of the run finished:
        each part a dict of its arrays plus `meta`; None when nothing was saved."""
        files = sorted(glob.glob(os.path.join(self.ckpt, "part-*.npz")))
        if not files:
            return None
        # grouped by the process count that wrote them (a run resumed with another
        # count leaves the old files until its own supersede them)
        groups: dict[int, dict[int, dict[int, str]]] = {}
        for path in files:
            try:
                with np.load(path) as f:
                    meta = json.loads(str(f["meta_json"]))
            except (OSError, ValueError, KeyError):
                raise ConfigError(f"{path}: an unreadable checkpoint") from None
            found = groups.setdefault(int(meta["processes"]), {})
            found.setdefault(int(meta["process"]), {})[int(meta["chunk"])] = path
        best = None
        for n_proc, found in groups.items():
            if sorted(found) != list(range(n_proc)):
                continue  # not every process of that run saved
            chunk = min(max(chunks) for chunks in found.values())
            if all(chunk in chunks for chunks in found.values()) and (
                    best is None or chunk > best[1]):
                best = (n_proc, chunk)
        if best is None:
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
        _io.write_json(os.path.join(self.ckpt, f"record-{process}.json"), record)

    def load_records(self) -> list[dict]:
        """Every process's record of finished work (none: an empty list)."""
        out = []
        for path in sorted(glob.glob(os.path.join(self.ckpt, "record-*.json"))):
            try:
                with open(path) as f:
                    out.append(json.load(f))
            except (OSError, ValueError):
                raise ConfigError(f"{path}: an unreadable checkpoint") from None
        return out
