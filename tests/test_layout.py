"""The package's shape: layers that import only downwards, no import circle, every package installed."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "cheetah_jax"
EXPERIMENTS = ROOT / "experiments"

# Lowest first; a module may import its own layer and the layers below, never above. An entry names a module or
# package below cheetah_jax; the longest entry that prefixes a module decides its layer.
LAYERS = [
    {"config"},
    {"io", "compilation", "lifetime", "phases", "threads"},
    {"terrain", "mjcf"},
    {"kinematics"},  # the legs of the MJCF: forward and inverse kinematics
    {"leg_limits"},  # what the legs reach and push: the "mjcf" robot limits
    {"robot"},
    {"program"},
    {"optim"},
    {"solvers.status", "solvers.output"},  # result types, read by the plan file format
    {"plan", "verify"},
    {"relaxed", "solvers"},
    {"compare", "cells", "runner", "plots", "render"},
    {"brax_bridge", "rl"},
    {"experiments"},
    {"cli"},
]
LAYER_OF = {part: i for i, parts in enumerate(LAYERS) for part in parts}


def module_files() -> dict[str, Path]:
    files = {}
    for root, prefix in ((PACKAGE, "cheetah_jax"), (EXPERIMENTS, "cheetah_jax.experiments")):
        for path in root.rglob("*.py"):
            if root is PACKAGE and EXPERIMENTS in path.parents:
                continue
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            files[".".join([prefix, *parts])] = path
    return files


def imports_of(path: Path, modules: set[str]) -> set[str]:
    """Every project module ``path`` imports, at module level or deferred inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names if alias.name.startswith("cheetah_jax")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cheetah_jax"):
            submodules = {f"{node.module}.{alias.name}" for alias in node.names} & modules
            found |= submodules or {node.module}
    return {name for name in found if name in modules}


def import_graph() -> dict[str, set[str]]:
    files = module_files()
    return {name: imports_of(path, set(files)) for name, path in files.items()}


def layer(module: str) -> int | None:
    parts = module.split(".")[1:]
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in LAYER_OF:
            return LAYER_OF[".".join(parts[:end])]
    return None if parts else -1


def test_every_module_belongs_to_a_layer():
    unplaced = sorted(m for m in import_graph() if layer(m) is None)
    assert not unplaced, f"add {unplaced} to LAYERS in tests/test_layout.py"


def test_imports_only_go_down_the_layers():
    upward = [(a, b) for a, targets in import_graph().items() for b in targets
              if layer(b) > layer(a)]
    assert not upward, upward


def test_the_config_layer_imports_nothing_else_of_ours():
    graph = import_graph()
    outside = {(a, b) for a, targets in graph.items() if a.startswith("cheetah_jax.config")
               for b in targets if not b.startswith("cheetah_jax.config")}
    assert not outside, outside


def with_parent_packages(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """Importing ``a.b.c`` runs ``a.b``'s ``__init__`` first: those edges count for circles too."""
    out = {}
    for module, targets in graph.items():
        parents = {".".join(t.split(".")[:i]) for t in targets for i in range(2, t.count(".") + 1)}
        out[module] = targets | {p for p in parents if p in graph and not module.startswith(p + ".") and p != module}
    return out


def test_there_is_no_import_circle():
    graph = with_parent_packages(import_graph())
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                return stack[stack.index(target):] + [target]
            if target not in state and (circle := visit(target)):
                return circle
        stack.pop()
        state[node] = 2
        return None

    for module in sorted(graph):
        if module not in state:
            circle = visit(module)
            assert circle is None, " -> ".join(circle)


def test_every_package_is_installed():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    packages = {name for name, path in module_files().items() if path.name == "__init__.py"}
    assert packages == listed


def test_library_modules_hold_no_argparse():
    for name, path in module_files().items():
        if not name.startswith("cheetah_jax.cli"):
            assert "argparse" not in path.read_text(), name
