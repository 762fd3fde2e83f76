"""Files: written whole or not at all (temporary name, then rename)."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import stat
import tempfile
import threading

import numpy as np

# What the studies report as they go when called from Python without a
# `progress=` or `log=` callback: `logging.basicConfig(level=logging.INFO)` shows it.
LOG = logging.getLogger("jaxwalk")

# Set by the command line's Ctrl-C handler. Long runs check it between chunks and
# before writing, so that an interrupt never ends in a results file even if a
# library call in progress swallowed the KeyboardInterrupt.
INTERRUPT = threading.Event()


def check_interrupt() -> None:
    if INTERRUPT.is_set():
        raise KeyboardInterrupt


def free_memory() -> int | None:
    """Bytes of memory free for a new allocation (Linux: MemAvailable), or None
    where the system does not say."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def short(value, limit: int = 80) -> str:
    """`repr(value)` (a string: the string itself) cut to `limit` characters, for
    messages that echo what a user gave (a 100 000-character key stays one line)."""
    text = value if isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path beside `path`; rename it onto `path` on success,
    remove it on any error or interrupt, so readers never see a partial file."""
    directory = os.path.dirname(os.path.abspath(path)) or "."
    base = os.path.basename(path)
    if os.path.exists(path) and not os.path.isfile(path):
        # the rename would replace a folder's name, a device node or a FIFO
        raise OSError(f"{path}: exists and is not a regular file; not replaced")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=".part", dir=directory)
    except OSError as e:
        raise OSError(f"{path}: cannot be written ({e.strerror})") from None
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        try:
            yield tmp
        except OSError as e:
            if e.filename is None and e.errno is None:
                raise
            # a full disk or a lost folder: name the file meant, not the temporary
            raise OSError(f"{path}: could not be written ({e.strerror or e})") from None
        check_interrupt()
        os.chmod(tmp, 0o666 & ~umask)  # as an ordinary new file, not mkstemp's 0600
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def plain(obj):
    """`json`'s fallback for the studies' result records (their `to_dict()`)."""
    to_dict = getattr(obj, "to_dict", None)
    if to_dict is None:
        raise TypeError(f"{type(obj).__name__} is not JSON serializable")
    return to_dict()


def json_text(obj, **kw) -> str:
    """`json.dumps` that also writes the studies' result records."""
    return json.dumps(obj, default=plain, **kw)


def write_json(path: str, obj) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2, default=plain)
            f.write("\n")


def write_csv(path: str, header, rows) -> None:
    """Write a CSV table (None written as an empty cell), atomically."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(["" if v is None else v for v in row] for row in rows)
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write(buf.getvalue())


def write_table_and_json(stem: str, header, rows, doc) -> list[str]:
    """A study's files: `stem.csv` (the table `header`, `rows`) and `stem.json`
    (the whole result `doc`), each whole or not at all; returns their paths."""
    write_csv(stem + ".csv", header, rows)
    write_json(stem + ".json", doc)
    return [stem + ".csv", stem + ".json"]


def write_npz(path: str, arrays: dict, meta: dict | None = None) -> None:
    """Write arrays (and a JSON `meta` string) as .npz, atomically."""
    data = {k: np.asarray(v) for k, v in arrays.items()}
    if meta is not None:
        data["meta_json"] = np.asarray(json.dumps(meta))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **data)


def check_output_path(path: str, what: str | None = None) -> None:
    """An OSError (one line, beginning with `what`, default `--out PATH`) when
    `path` exists and is neither a regular file nor a folder (a device, FIFO or
    socket: a write would go into it or replace it), or is a symbolic link that
    leads nowhere or in a loop."""
    what = what or f"--out {path}"
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):  # the folder's checks say more
        if os.path.islink(path):
            raise OSError(f"{what}: a symbolic link to nothing ({os.readlink(path)!r}); "
                          "give another path") from None
        return
    except OSError as e:
        raise OSError(f"{what}: cannot be used ({e.strerror})") from None
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        kind = ("a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
        raise OSError(f"{what}: {kind}, not a regular file or folder; results go into "
                      "a file or folder of their own")


def _existing_parent(path: str) -> str:
    """The nearest of `path` and its parents that exists."""
    parent = os.path.abspath(path)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    return parent


def make_folder(folder: str, what: str) -> None:
    """Create `folder` (and its parents) and check that files can be written in
    it (by creating and removing one); an OSError of one line naming `what`
    otherwise: a file where a folder is meant, no permission."""
    check_output_path(folder, what)
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise OSError(f"{what}: {folder!r} is a file, not a folder")
    parent = _existing_parent(folder)
    if not os.path.isdir(parent):
        raise OSError(f"{what}: {parent!r} is a file, not a folder")
    try:
        os.makedirs(folder, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".jaxwalk-probe.", dir=folder)
    except OSError as e:
        raise OSError(f"{what}: folder {folder!r} is not writable ({e.strerror})") from None
    os.close(fd)
    os.remove(probe)


def check_writable(path: str, *, create_folder: bool = False) -> None:
    """Raise OSError (one line naming the path) now if a file cannot be written
    at `path`, before any work: `path` a folder, its folder missing (created
    instead with `create_folder`), a file where the folder should be, or no
    permission."""
    directory = os.path.dirname(os.path.abspath(path)) or "."
    what = f"output {path!r}"
    check_output_path(path, what)
    if os.path.isdir(path):
        raise OSError(f"{what} is a folder; give a file name")
    if (not os.path.isdir(directory) and not create_folder
            and os.path.isdir(_existing_parent(directory))):
        raise OSError(f"{what}: folder {directory!r} does not exist")
    make_folder(directory, what)
