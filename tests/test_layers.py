"""The package's layers import downward only.

Layers, lowest first: utilities (logging, file writing, set-up), physics
(`_physics/`), simulation (`_sim/`: solvers, strategies, rollouts), walkers, config,
runs (`_runs/`: result folders, several processes), studies (`_studies/`: step map,
cell map, continuation, design, sweep, robustness, report), plots, the command line. A module may import its own layer or any below;
a study never draws and nothing below the command line reads it. Every import of a
jaxwalk module counts, function-local ones included (they are how a cycle hides).
"""

from __future__ import annotations

import ast
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1] / "jaxwalk"
TESTS = ROOT.parent / "tests"
# what a test may import: the package's public modules (no underscore module, no
# underscore name), so that the files behind them can move without a test noticing
PUBLIC_MODULES = {"jaxwalk", "jaxwalk.internal", "jaxwalk.plots", "jaxwalk.walkers"}

LAYERS = [
    ("utilities", ["_io", "_lazy", "_setup", "_version"]),
    ("physics", ["_physics"]),
    ("simulation", ["_sim"]),
    ("walkers", ["walkers"]),
    ("config", ["_config"]),
    ("runs", ["_runs"]),
    ("studies", ["_studies"]),
    ("plots", ["plots"]),
    ("command line", ["_cli", "__main__"]),
    # the package namespace and `jaxwalk.internal`: their lazy tables name every
    # layer's public names and building blocks (the command line among them);
    # they stand outside the order
    ("package", ["__init__", "internal"]),
]
LEVEL = {m: i for i, (_, mods) in enumerate(LAYERS) for m in mods}


def _top(parts):
    """The layer unit of a module path inside the package (`walkers` as one; a
    name that is no module, `from . import __version__`, is the package's)."""
    if not parts or not ((ROOT / parts[0]).is_dir() or (ROOT / f"{parts[0]}.py").is_file()):
        return "__init__"
    return parts[0]


def _imports():
    """(importer, imported, file, line) for every relative import in the package."""
    for f in sorted(ROOT.rglob("*.py")):
        rel = f.relative_to(ROOT).with_suffix("").parts
        pkg = list(rel[:-1])
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("jaxwalk."):
                        yield _top(rel), _top(a.name.split(".")[1:]), f.name, node.lineno
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level == 0:
                if node.module and node.module.startswith("jaxwalk."):
                    yield _top(rel), _top(node.module.split(".")[1:]), f.name, node.lineno
                continue
            base = pkg[:len(pkg) - (node.level - 1)]
            if node.module:
                targets = [base + node.module.split(".")]
            else:
                targets = [base + [a.name] for a in node.names]
            for t in targets:
                yield _top(rel), _top(t), f.name, node.lineno


def test_every_module_has_a_layer():
    units = {_top(f.relative_to(ROOT).with_suffix("").parts) for f in ROOT.rglob("*.py")}
    assert units - set(LEVEL) == set(), "give each new module a layer in LAYERS"


@pytest.mark.parametrize("name", [n for n, _ in LAYERS])
def test_no_import_runs_up_a_layer(name):
    bad = [f"{f}:{line}: {a} ({LAYERS[LEVEL[a]][0]}) imports {b} ({LAYERS[LEVEL[b]][0]})"
           for a, b, f, line in _imports()
           if LAYERS[LEVEL[a]][0] == name and a != b and b != "__init__"
           and LEVEL[b] > LEVEL[a]]
    assert bad == []


def test_the_studies_import_no_cycle():
    graph: dict[str, set[str]] = {}
    for a, b, _, _ in _imports():
        if a != b:
            graph.setdefault(a, set()).add(b)

    def reach(start):
        seen, stack = set(), [start]
        while stack:
            for nxt in graph.get(stack.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append(nxt)
        return seen

    assert sorted(m for m in graph if m in reach(m)) == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    # the check itself: a physics module importing the command line is caught
    pkg = tmp_path / "jaxwalk"
    pkg.mkdir()
    (pkg / "_physics").mkdir()
    (pkg / "_physics" / "_contact.py").write_text("def f():\n    from .._cli import main\n")
    (pkg / "_cli.py").write_text("")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", pkg)
    found = [(a, b) for a, b, _, _ in _imports()]
    assert ("_physics", "_cli") in found


def _private_uses(source: str, name: str):
    """Imports of jaxwalk's underscore modules or names, and attributes with an
    underscore read from a jaxwalk module, in one test file's `source`."""
    tree = ast.parse(source)
    aliases = {"jaxwalk"}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] != "jaxwalk":
                    continue
                if a.name not in PUBLIC_MODULES:
                    yield f"{name}:{node.lineno}: import {a.name}"
                aliases.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "jaxwalk":
            if node.module not in PUBLIC_MODULES:
                yield f"{name}:{node.lineno}: from {node.module}"
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    yield f"{name}:{node.lineno}: {a.name} from {node.module}"
                if f"{node.module}.{a.name}" in PUBLIC_MODULES:
                    aliases.add(a.asname or a.name)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") \
                and not node.attr.startswith("__"):
            chain, root = [node.attr], node.value
            while isinstance(root, ast.Attribute):
                chain.append(root.attr)
                root = root.value
            if isinstance(root, ast.Name) and root.id in aliases:
                yield f"{name}:{node.lineno}: {'.'.join([root.id, *chain[::-1]])}"


def test_the_tests_use_public_modules_only():
    bad = [u for f in sorted(TESTS.glob("*.py"))
           for u in _private_uses(f.read_text(encoding="utf-8"), f.name)]
    assert bad == []


def test_the_public_check_sees_a_private_import():
    src = ("import jaxwalk as jw\nimport jaxwalk.internal as jwi\n"
           "from jaxwalk._sim._strategies import DSLF\nfrom jaxwalk.internal import _x\n"
           "jw.walkers._compass\njwi._WHERE\njw.__version__\n")
    assert [u.split(": ", 1)[1] for u in _private_uses(src, "t.py")] == [
        "from jaxwalk._sim._strategies", "_x from jaxwalk.internal", "jw.walkers._compass",
        "jwi._WHERE"]


def test_the_namespaces_name_what_exists():
    import jaxwalk
    import jaxwalk.internal

    for ns in (jaxwalk, jaxwalk.internal):
        missing = [n for n in ns.__all__ if not hasattr(ns, n)]
        assert missing == [], ns.__name__


def test_dir_lists_the_public_names_and_static_tools_see_the_same():
    # `dir(jaxwalk)` holds the public names (and dunders, public submodules), not
    # the namespace's helpers; the names a static tool reads from the
    # TYPE_CHECKING imports are those of the lazy table, each from its module.
    import types

    import jaxwalk

    # (public submodules imported so far, e.g. `walkers`, `plots`, `configs`, are
    # listed too, as in any package)
    extra = [n for n in dir(jaxwalk) if not n.startswith("__") and n not in jaxwalk.__all__
             and not isinstance(getattr(jaxwalk, n), types.ModuleType)]
    assert extra == []
    tree = ast.parse((ROOT / "__init__.py").read_text(encoding="utf-8"))
    table = [ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
             and getattr(n.targets[0], "id", "") == "_WHERE"]
    assert len(table) == 1
    _WHERE = table[0]
    typed = {}
    for node in tree.body:
        if isinstance(node, ast.If) and getattr(node.test, "id", "") == "TYPE_CHECKING":
            for imp in node.body:
                for a in imp.names:
                    typed[a.asname or a.name] = (imp.module.lstrip("."), a.name)
    assert sorted(typed) == sorted(_WHERE)
    for name, (module, attr) in typed.items():
        mod, _, real = _WHERE[name].partition(":")
        assert (module, attr) == (mod, real or name), name


def test_every_package_of_the_tree_is_installed():
    # pyproject.toml names the packages to install: a package folder it leaves
    # out imports from the source tree but not from an installed jaxwalk
    import tomllib

    conf = tomllib.loads((ROOT.parent / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(conf["tool"]["setuptools"]["packages"])
    tree = {".".join(("jaxwalk", *f.parent.relative_to(ROOT).parts))
            for f in ROOT.rglob("__init__.py")}
    assert tree - listed == set()
