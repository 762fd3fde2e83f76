"""Finding the walker a config's `[walker] type` names, and checking it.

`type` is one of:

- the name of a walker jaxwalk ships (`"compass"`, `"flatfoot"`, `"kneed"`);
- `"path/to/file.py:NAME"`: the [`Walker`][jaxwalk.Walker] bound to `NAME` at the
  top level of a Python file (a relative path is taken from the config file's
  folder, or from the working folder for a config made in Python);
- `"package.module:NAME"`: the same in an importable module;
- the name of an entry point in the group `jaxwalk.walkers` of an installed
  package (`[project.entry-points."jaxwalk.walkers"] torso = "mypkg.walkers:TORSO"`).

A config records the walker by a type that finds it again from anywhere: a file's
absolute path, a module's or entry point's name; beside it, for a walker of the
user's own, the SHA-256 of the file that defines it, so that results made with
one version of a walker are not mixed with another's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import os
import sys
import traceback

from ._base import Walker

ENTRY_POINT_GROUP = "jaxwalk.walkers"


class WalkerError(ValueError):
    """A walker that cannot be found, loaded or used, worded for the user (one
    line)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Found:
    """A walker and how a config records it: `type` (finds it again from any
    folder) and `sha256` (of the file that defines it; None for a shipped
    walker)."""

    walker: Walker
    type: str
    sha256: str | None
    file: str | None

    @property
    def where(self) -> str:
        """'FILE: walker NAME' (or 'walker NAME'): how errors name it."""
        return f"{self.file}: walker {self.walker.name}" if self.file else \
            f"walker {self.walker.name}"

    @property
    def shipped(self) -> bool:
        """Whether it is one of the walkers jaxwalk ships (tested with the package:
        the checks of a user's walker are skipped)."""
        return _shipped().get(self.type) is self.walker


# absolute file path -> (sha256 of its text, module): a file is executed once per
# version of its text, so a walker object (and every program compiled for it)
# is the same for every config that names it
_FILES: dict[str, tuple[str, object]] = {}


def _shipped():
    from . import WALKERS

    return WALKERS


def _entry_points():
    import importlib.metadata as md

    return {ep.name: ep for ep in md.entry_points(group=ENTRY_POINT_GROUP)}


def _digest(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _where_raised(e: BaseException, path: str | None) -> str:
    """' (FILE line N)' of the innermost frame of the traceback in `path` (or
    the innermost frame at all)."""
    frames = traceback.extract_tb(e.__traceback__)
    mine = [f for f in frames if path and os.path.abspath(f.filename) == path]
    frame = (mine or frames or [None])[-1]
    return "" if frame is None else f" ({os.path.basename(frame.filename)} line {frame.lineno})"


def _raised(what: str, e: BaseException, path: str | None = None) -> WalkerError:
    text = " ".join(str(e).split()) or type(e).__name__
    if len(text) > 300:
        text = text[:297] + "..."
    return WalkerError(f"{what} raised {type(e).__name__}: {text}{_where_raised(e, path)}")


def _load_file(path: str, spec: str):
    """The module made by executing the Python file `path` (once per version of
    its text)."""
    if not os.path.exists(path):
        raise WalkerError(f"walker.type = {spec!r}: no such file {path}")
    if not os.path.isfile(path):
        raise WalkerError(f"walker.type = {spec!r}: {path} is not a file")
    digest = _digest(path)
    known = _FILES.get(path)
    if known is not None and known[0] == digest:
        return known[1], digest
    name = "jaxwalk_walker_" + hashlib.sha256(path.encode()).hexdigest()[:12]
    module_spec = importlib.util.spec_from_file_location(name, path)
    if module_spec is None or module_spec.loader is None:
        raise WalkerError(f"walker.type = {spec!r}: {path} is not a Python file")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # dataclasses and pickling look their module up
    try:
        module_spec.loader.exec_module(module)
    except Exception as e:  # noqa: BLE001 - any error of the user's file, in one line
        sys.modules.pop(name, None)
        raise _raised(f"walker.type = {spec!r}: loading {path}", e, path) from None
    _FILES[path] = (digest, module)
    return module, digest


def _walkers_in(module) -> list[str]:
    return sorted(k for k, v in vars(module).items() if isinstance(v, Walker))


def _named(module, name: str, spec: str, where: str) -> Walker:
    if not name.isidentifier():
        raise WalkerError(f"walker.type = {spec!r}: {name!r} is not a Python name")
    if not hasattr(module, name):
        has = ", ".join(_walkers_in(module)) or "none"
        raise WalkerError(f"walker.type = {spec!r}: {where} has no {name} (its "
                          f"walkers: {has})")
    obj = getattr(module, name)
    if not isinstance(obj, Walker):
        raise WalkerError(f"walker.type = {spec!r}: {where}'s {name} is a "
                          f"{type(obj).__name__}, not a jaxwalk.Walker")
    return obj


def _not_shipped_name(w: Walker, spec: str) -> None:
    shipped = _shipped()
    if w.name in shipped and shipped[w.name] is not w:
        raise WalkerError(f"walker.type = {spec!r}: the walker is named {w.name!r}, "
                          "the name of a walker jaxwalk ships; give it another name")


def find_walker(spec, base_dir: str | None = None) -> Found:
    """The walker `spec` names (module doc), or a WalkerError (one line).

    `base_dir`: the folder a relative file path is taken from (the config
    file's; None: the working folder). A `Walker` object is taken as it is, and
    recorded by where it is defined (`_type_of`)."""
    shipped = _shipped()
    if isinstance(spec, Walker):
        return _found_object(spec)
    if not isinstance(spec, str) or not spec.strip():
        raise WalkerError(f"walker.type = {spec!r}: must be a walker's name, "
                          "'FILE.py:NAME' or 'MODULE:NAME'")
    if spec in shipped:
        return Found(shipped[spec], spec, None, None)
    if ":" not in spec:
        eps = _entry_points()
        if spec in eps:
            try:
                obj = eps[spec].load()
            except Exception as e:  # noqa: BLE001
                raise _raised(f"walker.type = {spec!r}: loading entry point "
                              f"{eps[spec].value}", e) from None
            if not isinstance(obj, Walker):
                raise WalkerError(f"walker.type = {spec!r}: entry point "
                                  f"{eps[spec].value} is a {type(obj).__name__}, "
                                  "not a jaxwalk.Walker")
            _not_shipped_name(obj, spec)
            module = sys.modules.get(eps[spec].module)
            file = getattr(module, "__file__", None)
            return Found(obj, spec, file and _digest(file), file)
        known = sorted(shipped) + sorted(eps)
        raise WalkerError(f"walker.type = {spec!r}: unknown walker; allowed: "
                          f"{', '.join(known)}, or 'FILE.py:NAME', 'MODULE:NAME'")
    where, _, name = spec.rpartition(":")
    if where.endswith(".py") or "/" in where or os.sep in where:
        path = os.path.abspath(os.path.join(base_dir or os.getcwd(),
                                            os.path.expanduser(where)))
        module, digest = _load_file(path, spec)
        w = _named(module, name, spec, path)
        _not_shipped_name(w, spec)
        return Found(w, f"{path}:{name}", digest, path)
    try:
        module = importlib.import_module(where)
    except ModuleNotFoundError as e:
        if e.name and where.startswith(e.name):
            raise WalkerError(f"walker.type = {spec!r}: no module named {e.name!r} "
                              "(a file's path ends in .py)") from None
        raise _raised(f"walker.type = {spec!r}: importing {where}", e) from None
    except Exception as e:  # noqa: BLE001
        raise _raised(f"walker.type = {spec!r}: importing {where}", e) from None
    w = _named(module, name, spec, f"module {where}")
    _not_shipped_name(w, spec)
    file = getattr(module, "__file__", None)
    return Found(w, spec, file and _digest(file), file)


def _found_object(w: Walker) -> Found:
    """A Walker object recorded by where it is bound at a module's top level: a
    shipped walker by its name, one of a file loaded here by the file's path,
    one of an importable module (`__main__` too) by the module's name."""
    shipped = _shipped()
    if shipped.get(w.name) is w:
        return Found(w, w.name, None, None)
    _not_shipped_name(w, w.name)
    for path, (digest, module) in _FILES.items():
        for k, v in vars(module).items():
            if v is w:
                return Found(w, f"{path}:{k}", digest, path)
    modname = getattr(w.build, "__module__", None)
    module = sys.modules.get(modname) if modname else None
    for k, v in vars(module).items() if module is not None else ():
        if v is w:
            file = getattr(module, "__file__", None)
            return Found(w, f"{modname}:{k}", file and _digest(file), file)
    raise WalkerError(f"walker {w.name}: not bound to a name at the top level of its "
                      "module, so a config cannot name it; define it as "
                      "`NAME = jaxwalk.Walker(...)` in a file or module")


def initial_spec(walker_type) -> dict:
    """The `[initial]` Param table of the walker a results file records (by name
    or type), or {} where it cannot be found (a picture's axis labels then go
    without units)."""
    try:
        return find_walker(walker_type).walker.initial
    except WalkerError:
        return {}


# (walker, strategies, static values, full state given) already checked
_CHECKED: set = set()


def check_model(found: Found, p: dict, init: dict, strategies: dict) -> None:
    """Build a walker's model, initial state and angles abstractly (`jax.eval_shape`:
    nothing is computed or compiled) and check that they fit jaxwalk, or raise a
    WalkerError naming the file, the walker and what is wrong: its build or state
    raising, a coordinate count other than `n_q`, feet other than two named
    "left" and "right" (the phase bookkeeping and the footfall section assume
    them), strategies without the ones every study reads (phases, failure,
    periodicity) or naming elements the walker lacks, a state of the wrong shape.
    Once per walker, strategies and static values in a process."""
    import jax
    import jax.numpy as jnp

    w = found.walker
    statics = tuple(sorted((k, repr(v)) for k, v in {**p, **init}.items()
                           if not isinstance(v, float)))
    key = (w, repr(sorted(strategies.items())), statics)
    if key in _CHECKED:
        return
    where = found.where
    # abstract float64 values, under x64 for this check only: nothing here may
    # start JAX's backend (the command line configures it after reading the config)
    scalar = jax.ShapeDtypeStruct((), jnp.float64)
    floats = {k: scalar for k, v in p.items() if isinstance(v, float)}
    fixed = {k: v for k, v in p.items() if k not in floats}
    ifloats = {k: scalar for k, v in init.items() if isinstance(v, float)}
    ifixed = {k: v for k, v in init.items() if k not in ifloats}
    path = found.file and os.path.abspath(found.file)
    with jax.enable_x64(True):
        _check_abstract(w, where, path, strategies, floats, fixed, ifloats, ifixed, init)
    _CHECKED.add(key)


def _check_abstract(w, where, path, strategies, floats, fixed, ifloats, ifixed, init):
    import jax
    import jax.numpy as jnp

    from .._sim._strategies import (
        FailureDetection,
        Periodicity,
        PhaseBookkeeping,
        order_problem,
    )

    try:
        model = jax.eval_shape(lambda f: w.build({**fixed, **f}, dict(strategies)), floats)
    except Exception as e:  # noqa: BLE001 - the user's code, in one line
        raise _raised(f"{where}: building its model", e, path) from None
    st = getattr(model, "structure", None)
    if st is None:
        raise WalkerError(f"{where}: build returned a {type(model).__name__}, not a "
                          "jaxwalk.Model (ModelBuilder.build makes one)")
    if st.n_q != w.n_q:
        raise WalkerError(f"{where}: its model has {st.n_q} coordinates (the hip's x, y "
                          f"and {st.n_bodies} body angles), n_q = {w.n_q}")
    if st.foot_names != ("left", "right"):
        raise WalkerError(f"{where}: its feet are {', '.join(st.foot_names)}; jaxwalk's "
                          "phases and footfall section need two feet, 'left' (the first "
                          "contact's) and 'right'")
    kinds = {type(s): s for s in st.strategies}
    for need in (PhaseBookkeeping, FailureDetection, Periodicity):
        if not any(issubclass(k, need) for k in kinds):
            raise WalkerError(f"{where}: its strategies lack {need.__name__} (the "
                              "footfalls, falls and periodicity every study reads); "
                              "start from jaxwalk.default_strategies()")
    for s in st.strategies:
        check = getattr(s, "check", None)
        if check is None:
            raise WalkerError(f"{where}: strategy {s!r} is not a jaxwalk.Strategy")
        problem = check(st)
        if problem:
            raise WalkerError(f"{where}: {problem}")
    problem = order_problem(st.strategies)
    if problem:
        raise WalkerError(f"{where}: {problem}")
    if init.get("q") is None:
        try:
            y0 = jax.eval_shape(lambda f, i: w.initial_state({**fixed, **f},
                                                             {**ifixed, **i}),
                                floats, ifloats)
        except Exception as e:  # noqa: BLE001
            raise _raised(f"{where}: its initial_state", e, path) from None
        shape = getattr(y0, "shape", None)
        if shape != (2 * w.n_q,):
            raise WalkerError(f"{where}: its initial_state gives shape {shape}; a state "
                              f"(q, qd) of 2 n_q = {2 * w.n_q} values is needed")
    try:
        angles = jax.eval_shape(w.angles, jax.ShapeDtypeStruct((3, w.n_q), jnp.float64))
    except Exception as e:  # noqa: BLE001
        raise _raised(f"{where}: its angles", e, path) from None
    if not isinstance(angles, dict) or any(getattr(a, "shape", None) != (3,)
                                           for a in angles.values()):
        raise WalkerError(f"{where}: its angles(q) must give {{name: (T,)}} for q (T, n_q)")


def load_walker(spec, base_dir=None) -> Walker:
    """The [`Walker`][jaxwalk.Walker] a `[walker] type` names: a shipped walker's
    name, `"path/to/file.py:NAME"` (relative to `base_dir`, default the working
    folder), `"package.module:NAME"` or an entry point of the group
    `jaxwalk.walkers`; a [`WalkerError`][jaxwalk.WalkerError] (one line) if it
    cannot be found or loaded. A file is executed once per version of its text.

    ```python
    torso = load_walker("examples/torso.py:TORSO")
    ```
    """
    return find_walker(spec, None if base_dir is None else os.fspath(base_dir)).walker
