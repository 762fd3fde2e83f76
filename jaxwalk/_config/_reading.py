r"""Reading configs: TOML files (with `base = ...` includes, size and nesting
limits), the bundled configs by name, and `--set section.key=value` overrides
laid over a document.
"""

from __future__ import annotations

import importlib.resources
import os
import stat
import tomllib
from typing import Any

from .._io import short
from ._schema import ConfigError


def parse_override(item: str) -> tuple[list[str], Any]:
    """`section.key=value` -> (["section", "key"], value); value read as TOML, else
    taken as a string."""
    if "=" not in item:
        raise ConfigError(f"--set {short(item)!r}: expected section.key=value")
    path, text = item.split("=", 1)
    keys = path.strip().split(".")
    if len(keys) < 2 or not all(keys):
        raise ConfigError(f"--set {short(item)!r}: the key must be section.key")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    except RecursionError:
        raise ConfigError(f"--set {short(item)!r}: nested too deeply") from None
    except ValueError as e:  # valid TOML that Python will not read (a 5000-digit integer)
        raise ConfigError(f"--set {short(item)!r}: {short(str(e), 120)}") from None
    return keys, value


def apply_overrides(doc: dict, overrides) -> dict:
    """`doc` with `overrides` (`section.key=value` strings) laid over it (a copy);
    a TypeError when `overrides` is not a list of strings."""
    if isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides or ()):
        raise TypeError(f"overrides = {short(overrides)}: must be a list of "
                        "'section.key=value' strings")
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in doc.items()}
    for item in overrides or ():
        keys, value = parse_override(item)
        node = doc
        for k in keys[:-1]:
            nxt = node.get(k)
            if nxt is None:
                nxt = node[k] = {}
            elif not isinstance(nxt, dict):
                raise ConfigError(f"--set {short(item)!r}: {short(k)} is not a section")
            else:
                nxt = node[k] = dict(nxt)
            node = nxt
        node[keys[-1]] = value
    return doc


def resolve_path(path: str) -> str:
    """A config path, or the name of a bundled config (`compass`, `flatfoot`, ...)."""
    if os.path.exists(path):
        return path
    if os.path.islink(path):  # a link that leads nowhere, or in a loop
        try:
            os.stat(path)
        except OSError as e:
            raise ConfigError(f"config {short(path)!r}: a symbolic link that cannot be "
                              f"followed ({e.strerror})") from None
    name = path if path.endswith(".toml") else path + ".toml"
    try:
        bundled = importlib.resources.files("jaxwalk.configs") / os.path.basename(name)
        if bundled.is_file():
            return str(bundled)
    except ModuleNotFoundError:
        # the source tree itself (`python -m jaxwalk` from the repository's root
        # imports it ahead of the installed package): configs/ beside jaxwalk/
        tree = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                            "configs", os.path.basename(name))
        if os.path.isfile(tree):
            return tree
    raise ConfigError(f"config {short(path)!r}: no such file (nor a bundled config of "
                      "that name); "
                      f"bundled: {', '.join(bundled_configs())}")


def bundled_configs() -> list[str]:
    """The names of the bundled configs (`compass`, `flatfoot`, ...)."""
    try:
        files = [f.name for f in importlib.resources.files("jaxwalk.configs").iterdir()]
    except ModuleNotFoundError:  # the source tree: configs/ beside jaxwalk/
        tree = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                            "configs")
        files = os.listdir(tree) if os.path.isdir(tree) else []
    return sorted(f.removesuffix(".toml") for f in files if f.endswith(".toml"))


MAX_CONFIG_BYTES = 4 << 20  # a config is a page of settings; this is far past any


def read_toml(path: str, _seen=()) -> dict:
    """A config document. A top-level `base = "OTHER.toml"` (a path relative to
    this file, or a bundled config's name) reads OTHER first and lays this file's
    keys over it, section by section: a study config names its walker's config
    and gives only what it changes."""
    path = resolve_path(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise ConfigError(f"config {path!r}: cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"config {path!r}: " + ("a folder" if stat.S_ISDIR(st.st_mode)
                          else "not a regular file (a device, FIFO or socket)")
                          + "; a config is a TOML text file")
    if st.st_size > MAX_CONFIG_BYTES:
        raise ConfigError(f"config {path!r}: {st.st_size} bytes, more than a config's "
                          f"{MAX_CONFIG_BYTES} (a TOML text file of settings)")
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config {path!r}: not valid TOML ({e})") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"config {path!r}: not UTF-8 text (byte {e.start}); a config is "
                          "a TOML text file") from None
    except OSError as e:
        raise ConfigError(f"config {path!r}: cannot be read ({e.strerror})") from None
    except ValueError as e:  # valid TOML that Python will not read (a 5000-digit integer)
        raise ConfigError(f"config {path!r}: {short(str(e), 120)}") from None
    except RecursionError:
        raise ConfigError(f"config {path!r}: nested too deeply (a config is a few "
                          "tables of settings)") from None
    if "base" not in doc:
        return doc
    base = doc.pop("base")
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: base = {base!r}: must be the name or path of a config")
    near = os.path.join(os.path.dirname(os.path.abspath(path)), base)
    base_path = near if os.path.exists(near) else base
    if os.path.abspath(resolve_path(base_path)) in _seen or len(_seen) > 8:
        raise ConfigError(f"{path}: base = {base!r}: the configs name each other in a loop")
    merged = read_toml(base_path, (*_seen, os.path.abspath(path)))
    for sec, value in doc.items():
        if isinstance(value, dict) and isinstance(merged.get(sec), dict):
            merged[sec] = {**merged[sec], **value}
        else:
            merged[sec] = value
    return merged
