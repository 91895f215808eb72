"""The layer rule (docs/architecture.md): imports only run downward, and no layer pulls in what it must not.

Layers, bottom to top: base (data, cycles, shared helpers), ``sim``, ``envs``, ``control``, ``train``,
``evaluation``, ``analysis``, CLI (every ``cli`` module). Two checks:

* dynamic: each layer's modules are imported in a fresh interpreter whose meta-path finder refuses
  (and records) every module of a higher layer and every third-party package the layer must not use
  (``sim``: gymnasium, pettingzoo, torch; ``envs``/``control``: torch). An attempt counts even when the
  importing code catches the ImportError, so an optional import that reaches up fails too.
* static: every ``import`` statement of the package, at module top or inside a function, targets a
  module of the same layer or a lower one.
"""

from __future__ import annotations

import ast
import json
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "phev_marl"

LAYERS: tuple[str, ...] = ("base", "sim", "envs", "control", "train", "evaluation", "analysis", "cli")
"""Bottom to top."""

FORBIDDEN_THIRD_PARTY: dict[str, tuple[str, ...]] = {
    "base": ("gymnasium", "pettingzoo", "torch", "torchrl", "tensordict", "hydra", "omegaconf"),
    "sim": ("gymnasium", "pettingzoo", "torch", "torchrl", "tensordict", "hydra", "omegaconf"),
    "envs": ("torch", "torchrl", "tensordict", "hydra", "omegaconf"),
    "control": ("torch", "torchrl", "tensordict", "hydra", "omegaconf"),
}
"""Third-party packages a layer's modules must not import (beyond the project layers above it).
``envs.torchrl_env`` is the env layer's optional TorchRL view and is imported with torch allowed."""

NUMPY_ONLY: tuple[str, ...] = (
    "phev_marl.envs", "phev_marl.envs.options", "phev_marl.envs.rules", "phev_marl.envs.observation",
    "phev_marl.control", "phev_marl.control.controller", "phev_marl.control.learned",
    "phev_marl.control.numpy_actor", "phev_marl.control.exported", "phev_marl.control.policy_function",
)
"""The modules of a numpy-only deployment (an exported policy, its options and observation layout,
docs/deployment.md): they import neither the simulator's numba nor the views' packages nor scipy."""
NUMPY_ONLY_FORBIDDEN = ("numba", "gymnasium", "pettingzoo", "torch", "torchrl", "tensordict", "scipy", "hydra",
                        "omegaconf")

OPTIONAL_HEAVY = {"phev_marl.envs.torchrl_env"}
# Optional adapters for other libraries, imported only by their users: probed only where the library
# is installed (BenchMARL pins its own torchrl and lives in a venv of its own, examples/isolated/).
OPTIONAL_ADAPTERS = {"phev_marl.envs.benchmarl": "benchmarl"}

# The subprocesses import this checkout's package.
_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}


def layer_of(module: str) -> str:
    """The layer of a ``phev_marl`` module name."""
    parts = module.split(".")
    assert parts[0] == "phev_marl", module
    if parts[-1] in ("cli", "simulate_cli") or parts[-1].endswith("_cli"):
        return "cli"
    if len(parts) == 1 or parts[1].startswith("_") or parts[1] in ("cycles", "threads"):
        return "base"
    if parts[1] in LAYERS:
        return parts[1]
    raise AssertionError(f"module {module} is in no layer; add it to tests/test_layers.py and docs/architecture.md")


def package_modules() -> list[str]:
    """Every module of the package, by dotted name."""
    out = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join(parts))
    return out


def test_every_module_is_in_a_layer() -> None:
    for m in package_modules():
        layer_of(m)


_PROBE = r"""
import importlib, importlib.abc, json, sys
rank = {name: i for i, name in enumerate(LAYERS)}
attempts = []

def layer_of(module):
    parts = module.split(".")
    if parts[-1] in ("cli", "simulate_cli") or parts[-1].endswith("_cli"):
        return "cli"
    if len(parts) == 1 or parts[1].startswith("_") or parts[1] in ("cycles", "threads"):
        return "base"
    return parts[1]

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top == "phev_marl":
            if rank.get(layer_of(name), 0) > rank[LAYER]:
                attempts.append(name)
                raise ImportError(f"layer {LAYER} may not import {name} (layer {layer_of(name)})")
        elif top in FORBIDDEN:
            attempts.append(name)
            raise ImportError(f"layer {LAYER} may not import {name}")
        return None

sys.meta_path.insert(0, Block())
errors = {}
for m in MODULES:
    try:
        importlib.import_module(m)
    except Exception as exc:  # reported below
        errors[m] = f"{type(exc).__name__}: {exc}"
print(json.dumps({"attempts": sorted(set(attempts)), "errors": errors}))
"""


def _probe(layer: str, modules: list[str], forbidden: tuple[str, ...]) -> dict:
    code = (f"LAYERS = {list(LAYERS)!r}\nLAYER = {layer!r}\nMODULES = {modules!r}\nFORBIDDEN = {set(forbidden)!r}\n"
            + _PROBE)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=_ENV,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("layer", LAYERS[:-1])
def test_layer_imports_with_the_layers_above_blocked(layer: str) -> None:
    modules = [m for m in package_modules() if layer_of(m) == layer]
    modules = [m for m in modules if m not in OPTIONAL_ADAPTERS or importlib.util.find_spec(OPTIONAL_ADAPTERS[m])]
    plain = [m for m in modules if m not in OPTIONAL_HEAVY and m not in OPTIONAL_ADAPTERS]
    result = _probe(layer, plain, FORBIDDEN_THIRD_PARTY.get(layer, ()))
    assert result["attempts"] == [], f"layer {layer} tried to import {result['attempts']}"
    assert result["errors"] == {}, result["errors"]
    heavy = [m for m in modules if m in OPTIONAL_HEAVY or m in OPTIONAL_ADAPTERS]
    if heavy:
        pytest.importorskip("torch")
        result = _probe(layer, heavy, ())
        assert result["attempts"] == [] and result["errors"] == {}, result


def test_the_numpy_only_modules_import_with_numpy_alone() -> None:
    result = _probe("control", list(NUMPY_ONLY), NUMPY_ONLY_FORBIDDEN)
    assert result["attempts"] == [], f"the numpy-only modules tried to import {result['attempts']}"
    assert result["errors"] == {}, result["errors"]


def test_sim_imports_neither_gymnasium_nor_torch() -> None:
    code = ("import sys, phev_marl.sim; bad = [m for m in ('gymnasium', 'pettingzoo', 'torch') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env=_ENV)


def _imports(tree: ast.AST, module: str, is_package: bool) -> list[tuple[int, str]]:
    """``(line, target module)`` of every project import in a module's syntax tree."""
    out = []
    base = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "phev_marl"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                target = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "phev_marl":
                continue
            for a in node.names:  # ``from phev_marl import cycles``: the target is the submodule
                sub = f"{target}.{a.name}"
                out.append((node.lineno, sub if _is_module(sub) else target))
    return out


def _is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def test_no_import_statement_runs_upward() -> None:
    rank = {name: i for i, name in enumerate(LAYERS)}
    upward = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        is_package = rel.name == "__init__"
        module = ".".join(rel.parts[:-1] if is_package else rel.parts)
        src = layer_of(module)
        for line, target in _imports(ast.parse(path.read_text(), str(path)), module, is_package):
            if rank[layer_of(target)] > rank[src]:
                upward.append(f"{path.relative_to(ROOT)}:{line}: {src} imports {target} ({layer_of(target)})")
    assert upward == [], "imports that run upward:\n" + "\n".join(upward)


def test_the_layer_test_catches_an_upward_import(tmp_path) -> None:
    """The static check sees an import inside a function (the form that hid the arrows before)."""
    tree = ast.parse("def f():\n    from phev_marl.train.policy import load_controller\n")
    [(line, target)] = _imports(tree, "phev_marl.control.compare", False)
    assert (line, target, layer_of(target)) == (2, "phev_marl.train.policy", "train")
    assert LAYERS.index(layer_of(target)) > LAYERS.index(layer_of("phev_marl.control.compare"))


def test_gymnasium_ids_come_with_import_phev_marl() -> None:
    """``import phev_marl`` imports nothing else and registers the ids once Gymnasium is imported;
    ``gymnasium.make("phev_marl.envs:<id>")`` imports the env layer too."""
    code = ("import sys, phev_marl; assert 'gymnasium' not in sys.modules and 'phev_marl.envs' not in sys.modules; "
            "import gymnasium; assert 'phev_marl/MultiModePHEV-Joint-v0' in gymnasium.registry; "
            "assert 'phev_marl.envs' not in sys.modules; "
            "env = gymnasium.make('phev_marl.envs:phev_marl/MultiModePHEV-Joint-v0', cycle='udds'); "
            "assert env.reset(seed=0)[0].shape == (5,); assert 'torch' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env=_ENV)
