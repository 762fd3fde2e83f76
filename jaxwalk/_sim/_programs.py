r"""Programs traced once per machine: [`cached_jit`][] is `eqx.filter_jit` whose
traced programs are also kept on disk, beside JAX's compile cache.

JAX's compile cache keeps what XLA compiled, but every new process still traces
the Python function to a jaxpr and lowers it to StableHLO before it can look a
program up there; for a step map differentiated by `jax.jacfwd` through a
diffrax loop that takes seconds. A `cached_jit` function exports its program
(`jax.export`: the StableHLO, its input shapes and its output's structure) the
first time a machine traces it for a given set of static arguments and input
shapes, and a later process with the same key loads that file instead of
tracing; XLA's compile cache then serves the compiled program as before.

**On** exactly when JAX's compile cache is (`jax_compilation_cache_dir` set, as
[`configure`][jaxwalk.configure] does), unless the environment variable
`JAXWALK_TRACE_CACHE` is "0": the files are in its `traced/` folder. Off, or
for a call whose key cannot be written down (below), `cached_jit` is
`eqx.filter_jit`.

**The key** of a call, written as text and hashed: the function's module and
name, every static argument (the non-array leaves, and the static fields of
equinox modules, walked field by field), the shape, dtype and weak type of every
array argument, the source of every module of the jaxwalk package, the versions
of jax, jaxlib, equinox, diffrax, lineax, optimistix and numpy, JAX's float64
setting and its default backend (a program is exported for one platform). A
static value is written down only when its text is exact: numbers, strings,
booleans, None, enums, tuples, lists and dicts of them, numpy dtypes, arrays in
static fields (by their bytes), dataclasses and equinox modules of them, and
classes and plain functions defined in the jaxwalk package (whose source is in
the key). Anything else (a user's own strategy class, a lambda, a
function with a closure) has no exact text, and such a call is traced as
`eqx.filter_jit` traces it, every process.

Outputs: arrays (any pytree of them) and static values that pickle; a program
whose output does not pickle, or that `jax.export` cannot export (a host
callback), is not kept, and runs as `eqx.filter_jit` runs it. The exported
StableHLO is what the trace lowered to, and a program traced in this process or
read from its file is the same; XLA may still round a few such programs apart
from the direct trace's in the last digits (the user guide gives the measure),
so a machine's results agree bit for bit among runs with the cache on, and
among runs with it off.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import importlib.metadata
import os
import pickle
import tempfile
import threading
import types

import equinox as eqx
import jax
import numpy as np

_PACKAGES = ("jax", "jaxlib", "equinox", "diffrax", "lineax", "optimistix", "numpy")
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # jaxwalk/
_FORMAT = "1"  # the files' layout; a new one ignores the old files


COUNTS = {"read": 0, "written": 0}
"""Traced programs this process read from the trace cache and wrote to it (the
command line reports them with its compilations)."""


class _Unkeyable(Exception):
    """A static value whose text is not exact: the call is not kept on disk."""


@functools.cache
def _environment() -> str:
    """The part of every key that depends on the installation: the jaxwalk
    package's source and the versions of what traces its programs."""
    h = hashlib.sha256()
    for folder, dirs, files in sorted(os.walk(_ROOT)):
        dirs.sort()
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                h.update(os.path.relpath(path, _ROOT).encode())
                with open(path, "rb") as f:
                    h.update(f.read())
    versions = []
    for p in _PACKAGES:
        try:
            versions.append(f"{p}={importlib.metadata.version(p)}")
        except importlib.metadata.PackageNotFoundError:
            versions.append(f"{p}=none")
    return f"{_FORMAT};{h.hexdigest()};{','.join(versions)}"


def _ours(obj) -> bool:
    """A class or function defined in the jaxwalk package (its source in the key)."""
    module = getattr(obj, "__module__", None) or ""
    return module == "jaxwalk" or module.startswith("jaxwalk.")


def _name(obj) -> str:
    return f"{obj.__module__}.{obj.__qualname__}"


def _text(x, static: bool, out: list) -> None:
    """Append the exact text of `x` to `out` (arrays outside static fields: their
    shape, dtype and weak type; inside: their bytes too); raises `_Unkeyable`."""
    if x is None or isinstance(x, bool | int | float | complex | str | bytes):
        out.append(f"{type(x).__name__}:{x!r}")
    elif isinstance(x, jax.Array | np.ndarray | np.generic):  # eqx.is_array's
        weak = bool(getattr(x, "weak_type", False))
        out.append(f"array:{np.shape(x)}:{np.dtype(x.dtype).str}:{weak}")
        if static:
            out.append(hashlib.sha256(np.ascontiguousarray(x).tobytes()).hexdigest())
    elif isinstance(x, enum.Enum):
        out.append(f"enum:{_name(type(x))}:{x.name}")
    elif isinstance(x, np.dtype):
        out.append(f"dtype:{x.str}")
    elif isinstance(x, type):
        if not _ours(x) and x.__module__ != "builtins":
            raise _Unkeyable(x)
        out.append(f"class:{_name(x)}")
    elif isinstance(x, types.FunctionType):
        if not _ours(x) or x.__closure__ or "<" in x.__qualname__:
            raise _Unkeyable(x)  # a lambda, a closure: their values are not text
        out.append(f"function:{_name(x)}")
    elif isinstance(x, functools.partial):
        out.append("partial(")
        _text(x.func, True, out)
        _text(x.args, True, out)
        _text(x.keywords, True, out)
        out.append(")")
    elif isinstance(x, tuple | list):
        if type(x) not in (tuple, list) and not _ours(type(x)):
            raise _Unkeyable(type(x))  # a namedtuple of someone else's
        out.append(f"{_name(type(x))}[")
        for v in x:
            _text(v, static, out)
        out.append("]")
    elif isinstance(x, dict):
        if type(x) is not dict:
            raise _Unkeyable(type(x))
        out.append("dict{")
        for k in sorted(x, key=repr):
            _text(k, True, out)
            _text(x[k], static, out)
        out.append("}")
    elif dataclasses.is_dataclass(x):
        cls = type(x)
        if not (_ours(cls) or cls.__module__.split(".")[0] in _PACKAGES):
            raise _Unkeyable(cls)
        # an equinox module's static fields are in its treedef, not its leaves;
        # a dataclass that is no pytree node is a static leaf as a whole
        whole = static or not isinstance(x, eqx.Module) and _is_leaf(x)
        out.append(f"dataclass:{_name(cls)}(")
        for f in dataclasses.fields(x):
            out.append(f.name + "=")
            _text(getattr(x, f.name), whole or bool(f.metadata.get("static")), out)
        out.append(")")
    else:
        raise _Unkeyable(type(x))


def _is_leaf(x) -> bool:
    return jax.tree_util.treedef_is_leaf(jax.tree_util.tree_structure(x))


def call_key(fun, args, kwargs) -> str | None:
    """The hex key of calling `fun(*args, **kwargs)` (module doc), or None where a
    static value has no exact text or `fun` is not the jaxwalk package's (its
    source would not be in the key)."""
    if not (isinstance(fun, types.FunctionType) and _ours(fun)):
        return None
    out = [_environment(), f"x64={jax.config.jax_enable_x64}",
           f"backend={jax.default_backend()}", _name(fun)]
    try:
        _text((args, kwargs), False, out)
    except _Unkeyable:
        return None
    return hashlib.sha256("\n".join(out).encode()).hexdigest()


def _cache_dir() -> str | None:
    return jax.config.jax_compilation_cache_dir


def _folder() -> str | None:
    """The trace cache's folder: `traced/` in JAX's compile cache; None where that
    is off, or where the environment variable `JAXWALK_TRACE_CACHE` is "0"."""
    cache = _cache_dir()
    if not cache or os.environ.get("JAXWALK_TRACE_CACHE", "").strip() == "0":
        return None
    return os.path.join(cache, "traced")


class _Program:
    """One exported program loaded or made: its jitted call and its output's
    skeleton (the output's static part, and the treedef of its arrays)."""

    def __init__(self, exported, skeleton):
        self.call = jax.jit(exported.call)
        dyn, self.out_static = eqx.partition(
            skeleton, lambda v: isinstance(v, jax.ShapeDtypeStruct))
        self.out_tree = jax.tree.structure(dyn)

    def __call__(self, call, leaves):
        """The output of `call` (this program's jitted call, or its compiled
        form) on the argument leaves, as the function returns it."""
        outs = call(*leaves)
        return eqx.combine(jax.tree.unflatten(self.out_tree, outs), self.out_static)


def _export(fun, dyn_tree, static, leaves):
    """(exported, skeleton) of `fun` at these arguments, or None where it cannot
    be exported or its output not pickled."""
    seen = {}

    def flat(*ls):
        args, kwargs = eqx.combine(jax.tree.unflatten(dyn_tree, ls), static)
        out = fun(*args, **kwargs)
        dyn, st = eqx.partition(out, eqx.is_array)
        arrays, tree = jax.tree.flatten(dyn)
        seen["skeleton"] = eqx.combine(jax.tree.unflatten(
            tree, [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in arrays]), st)
        return arrays

    specs = [jax.ShapeDtypeStruct(np.shape(v), v.dtype,
                                  weak_type=bool(getattr(v, "weak_type", False)))
             for v in leaves]
    try:
        exported = jax.export.export(jax.jit(flat))(*specs)
        pickle.dumps(seen["skeleton"])
    except Exception:  # a host callback, an output that does not pickle, ...
        return None
    return exported, seen["skeleton"]


def _write(path: str, exported, skeleton) -> None:
    """Write the file atomically (a process that dies leaves no partial file);
    nothing where the program does not serialize."""
    try:
        data = pickle.dumps((bytes(exported.serialize()), skeleton))
    except Exception:  # e.g. no flatbuffers: the program is kept in memory only
        return
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".part")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # as an ordinary file (mkstemp's is private)
        os.replace(tmp, path)
        COUNTS["written"] += 1
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:
            pass


def _read(path: str):
    """The program in the file at `path`; None where there is none, or where it
    does not read back (damaged, or another layout): then it is traced again and
    the file rewritten."""
    try:
        with open(path, "rb") as f:
            blob, skeleton = pickle.load(f)
        program = _Program(jax.export.deserialize(bytearray(blob)), skeleton)
    except Exception:
        return None
    COUNTS["read"] += 1
    return program


class _CachedJit:
    """`cached_jit(fun)`: `key_fun` is the function keys are made of (`fun`
    itself; a test may trace through a wrapper of it under its key)."""

    def __init__(self, fun):
        self.fun = self.key_fun = fun
        self.jitted = eqx.filter_jit(fun)
        self.programs: dict[str, _Program | None] = {}
        self._ready: dict[str, threading.Thread] = {}  # prefetches, by key
        functools.update_wrapper(self, fun)

    def _key(self, args, kwargs) -> tuple[str | None, str | None]:
        """(the trace cache's folder, this call's key); the key is None where the
        call is traced as `eqx.filter_jit` traces it."""
        folder = _folder()
        return folder, call_key(self.key_fun, args, kwargs) if folder else None

    def _program(self, args, kwargs):
        """(the loaded or exported program, the array leaves of the arguments),
        or (None, None) where this call is traced as `eqx.filter_jit` traces it.
        A prefetch of the same program still running is waited for first."""
        folder, key = self._key(args, kwargs)
        if key is None:
            return None, None
        pending = self._ready.get(key)
        if pending is not None and pending is not threading.current_thread():
            pending.join()  # its program is then in self.programs, compiled
            self._ready.pop(key, None)
        dyn, static = eqx.partition((args, kwargs), eqx.is_array)
        leaves, dyn_tree = jax.tree.flatten(dyn)
        if key not in self.programs:
            path = os.path.join(folder, f"{self.key_fun.__name__}-{key}.jaxexport")
            program = _read(path)
            if program is None:
                made = _export(self.fun, dyn_tree, static, leaves)
                if made is not None:
                    _write(path, *made)
                    program = _Program(*made)
            self.programs[key] = program
        program = self.programs[key]
        return (program, leaves) if program is not None else (None, None)

    def __call__(self, *args, **kwargs):
        program, leaves = self._program(args, kwargs)
        if program is None:
            return self.jitted(*args, **kwargs)
        return program(program.call, leaves)

    def prefetch(self, *args, **kwargs) -> None:
        """Make the program of a call with these arguments ready in a thread of
        its own, while the caller goes on with other work: read or traced,
        exported, and compiled or loaded from JAX's compile cache, as a call
        would (the arrays' values are not read: zeros of the call's shapes and
        dtypes do). A later call with the same key runs it without tracing or
        compiling again, waiting for the thread where it has not finished. Its
        key must be the later call's exactly (the same static values, shapes,
        dtypes and weak types), or the work is wasted. Nothing where the call
        has no key (the trace cache off, a static value without exact text: the
        call then traces it itself), where a prefetch of it is running and
        where this process has its program already; an error in the thread is
        left to the call, which meets it again. Python
        waits for a running prefetch at exit, so that what it writes to the
        caches is whole."""
        _, key = self._key(args, kwargs)
        if key is None or key in self._ready or key in self.programs:
            return
        thread = threading.Thread(target=self._warm, args=(args, kwargs),
                                  name=f"jaxwalk prefetch {self.key_fun.__name__}")
        self._ready[key] = thread
        thread.start()

    def _warm(self, args, kwargs) -> None:
        try:
            self.lower(*args, **kwargs).compile()
        except Exception:  # the call itself meets it again, and raises it there
            pass

    def lower(self, *args, **kwargs):
        """Lowered for these arguments' shapes and static values, as
        `eqx.filter_jit`'s `.lower`: `.compile()` gives a function of the same
        arguments (the same program as a call runs, so that both share one
        compiled program)."""
        program, leaves = self._program(args, kwargs)
        if program is None:
            return self.jitted.lower(*args, **kwargs)
        return _Lowered(program, program.call.lower(*leaves))


class _Lowered:
    def __init__(self, program: _Program, lowered):
        self.program, self.lowered = program, lowered

    def compile(self):
        compiled, program = self.lowered.compile(), self.program

        def run(*args, **kwargs):
            dyn, _ = eqx.partition((args, kwargs), eqx.is_array)
            return program(compiled, jax.tree.leaves(dyn))

        return run


def cached_jit(fun):
    """`eqx.filter_jit(fun)` whose traced programs are kept on disk (module doc):
    called as `fun` is; `.lower(...)` lowers as `eqx.filter_jit` does;
    `.prefetch(...)` makes a call's program ready in the background."""
    return _CachedJit(fun)
