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


def test_the_own_walker_page_runs_from_python_and_the_command_line(
        monkeypatch, tmp_path, capsys):
    # The "Your own walker" page as a user runs it, from a copy of the repository's
    # examples/ (its outputs land in the copy): the Python block, then each command
    # of its command-line block, every one exiting 0.
    import shlex
    import shutil

    from helpers import check_image

    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(jw, "configure", lambda **kw: None)
    page = ROOT / "docs/own-walker.md"
    (code,) = [b for b in blocks(page) if "jw.configure()" in b]
    scope: dict = {}
    exec(compile(code, "docs/own-walker.md", "exec"), scope)
    assert int(scope["res"].outcome) == jw.Outcome.PERIODIC
    assert len(scope["cm"].gaits) == 1 and scope["fp"].stable
    assert abs(scope["fp"].speed - float(scope["res"].gait_speed)) < 1e-4
    assert scope["heavier"].params["m_t"] == 2.0
    check_image(tmp_path / "torso_stick.png")
    (cli,) = re.findall(r"```bash\n(.*?)```", page.read_text(), re.S)
    commands = [line.split("#")[0].strip() for line in cli.splitlines() if line.strip()]
    assert [c.split()[1] for c in commands] == ["keys", "simulate", "cellmap", "refine",
                                                "report", "plot"]
    printed = {}
    for command in commands:
        assert jw.main(shlex.split(command)[1:]) == 0, command
        printed[command.split()[1]] = capsys.readouterr().out
    assert "1 gait(s) converged" in printed["refine"] and "stable" in printed["refine"]
    assert "torso spring damping" in printed["report"]
    check_image(tmp_path / "torso_history.png")
