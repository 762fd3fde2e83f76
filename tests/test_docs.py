"""The Python examples of the README and the API site: every jaxwalk name they use
is public, every block is valid Python, and the cheap ones run as written."""

import ast
import pathlib
import re

import pytest

import jaxwalk as jw
from jaxwalk import plots

ROOT = pathlib.Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def blocks(page):
    return re.findall(r"```python\n(.*?)```", page.read_text(), re.S)


ALL = [(p.relative_to(ROOT).as_posix(), k, b) for p in PAGES for k, b in enumerate(blocks(p))]


def test_the_pages_have_examples():
    names = {p for p, _, _ in ALL}
    assert {"README.md", "docs/getting-started.md", "docs/api/config.md"} <= names


@pytest.mark.parametrize("page, k, code", ALL, ids=[f"{p}:{k}" for p, k, _ in ALL])
def test_an_example_uses_public_names_only(page, k, code):
    tree = ast.parse(code, filename=f"{page} block {k}")
    modules = {"jw": jw, "jaxwalk": jw, "plots": plots}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            assert node.module in ("jaxwalk", "jax", "jax.numpy", "numpy"), node.module
            if node.module == "jaxwalk":
                for a in node.names:
                    assert hasattr(jw, a.name), f"{page}: jaxwalk has no {a.name}"
        if isinstance(node, ast.Import):
            for a in node.names:
                assert not a.name.startswith("jaxwalk.") or a.name == "jaxwalk.plots", a.name
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in modules):
            assert not node.attr.startswith("_"), f"{page}: private {node.attr}"
            assert hasattr(modules[node.value.id], node.attr), \
                f"{page}: {node.value.id}.{node.attr} does not exist"


def test_the_config_page_example_runs(monkeypatch):
    # Loading and changing a config needs no compilation: it runs here as written
    # (configure is the test settings' own, not the user's default cache).
    monkeypatch.setattr(jw, "configure", lambda **kw: None)
    (code,) = blocks(ROOT / "docs/api/config.md")
    scope: dict = {}
    exec(compile(code, "docs/api/config.md", "exec"), scope)
    assert scope["steeper"].raw["ground"]["slope_deg"] != scope["cfg"].raw["ground"]["slope_deg"]
