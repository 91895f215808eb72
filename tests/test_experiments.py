"""The experiment scripts of ``experiments/`` import against the installed package and run nothing on
import; the package never imports them."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
SCRIPTS = sorted(p for p in EXPERIMENTS.rglob("*.py") if p.name != "__init__.py")


def test_every_series_is_indexed():
    index = (EXPERIMENTS / "README.md").read_text()
    series = sorted(p.name for p in EXPERIMENTS.iterdir() if p.is_dir() and not p.name.startswith(("_", ".")))
    assert series, "no experiment series found"
    for name in series:
        assert (EXPERIMENTS / name / "README.md").is_file(), f"experiments/{name}/ has no README.md"
        assert f"({name}/README.md)" in index, f"experiments/README.md does not link experiments/{name}/README.md"


@pytest.mark.parametrize("path", SCRIPTS, ids=[str(p.relative_to(EXPERIMENTS)) for p in SCRIPTS])
def test_script_imports_without_running(path, monkeypatch, capsys):
    # a script that ran on import would read argv or print; give it nothing to read
    monkeypatch.setattr(sys, "argv", [str(path)])
    name = "experiments_" + "_".join(path.relative_to(EXPERIMENTS).with_suffix("").parts)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    saved_path = list(sys.path)
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path[:] = saved_path
    out = capsys.readouterr()
    assert out.out == "" and out.err == "", f"{path.name} printed on import: {out.out or out.err}"
    tree = ast.parse(path.read_text())
    assert ast.get_docstring(tree), f"{path.name} has no module docstring saying what it does and how to run it"
    has_main_guard = any(isinstance(n, ast.If) and "__main__" in ast.unparse(n.test) for n in tree.body)
    if path.parent.name != "_lib":
        assert has_main_guard, f"{path.name} has no `if __name__ == \"__main__\":` guard"
        assert callable(getattr(module, "main", None)), f"{path.name} has no main()"


def test_package_never_imports_experiments():
    for path in (ROOT / "phev_marl").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            else:
                continue
            for n in names:
                assert not n.split(".")[0] in {"experiments", "_lib"}, f"{path} imports {n}"


@pytest.mark.parametrize("path", SCRIPTS, ids=[str(p.relative_to(EXPERIMENTS)) for p in SCRIPTS])
def test_script_uses_names_the_package_has(path):
    """Every ``from phev_marl... import name`` of a script (also inside its functions) resolves, so the
    scripts keep running against the installed package when its API moves."""
    imports = [n for n in ast.walk(ast.parse(path.read_text()))
               if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("phev_marl")]
    if any(n.module.startswith("phev_marl.train") for n in imports):
        pytest.importorskip("torch")
    for node in imports:
        module = importlib.import_module(node.module)
        for alias in node.names:
            assert hasattr(module, alias.name) or importlib.util.find_spec(f"{node.module}.{alias.name}"), \
                f"{path.name}: {node.module} has no {alias.name}"
