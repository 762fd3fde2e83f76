"""Namespaces that import their names on first use (`jaxwalk`, `jaxwalk.internal`),
so that importing them imports neither JAX nor matplotlib."""

from __future__ import annotations

import importlib
import types


def attach(package: str, where: dict):
    """`(__getattr__, __dir__)` for a module `package` whose names are those of
    `where` (name -> the module that defines it, relative to `jaxwalk`, or
    `module:attribute` where the name there differs)."""
    namespace = importlib.import_module(package)

    def __getattr__(name: str):
        mod = where.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        mod, _, attr = mod.partition(":")
        value = getattr(importlib.import_module(f"jaxwalk.{mod}"), attr or name)
        setattr(namespace, name, value)  # later lookups skip this function
        return value

    def __dir__():
        # the public names only: the table's, the public submodules imported so
        # far and the module's own dunders (not its helpers: `annotations`,
        # `TYPE_CHECKING`, `attach`)
        seen = {n for n, v in vars(namespace).items()
                if n.startswith("__") or (isinstance(v, types.ModuleType)
                                          and not n.startswith("_")
                                          and v.__name__.startswith(package + "."))}
        return sorted(seen | set(where))

    return __getattr__, __dir__
