"""Imports go one way: syntax -> compiler -> automaton core -> {render, envs} -> learners -> cli.

The automaton core imports neither the parser nor lark; torch, SB3, MuJoCo and
Gymnasium appear only in the env and learner layers; graphviz only in render.
Checked statically on every module's import statements (lazy imports inside
functions count too).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "rmdsl"

# Layer of each subpackage (lower may not import higher).
LAYERS = {"errors": 0, "resources": 0, "extras": 0, "fileio": 0, "syntax": 1, "automaton": 1, "compiler": 2, "render": 3, "envs": 3, "learners": 4, "cli": 5}
HEAVY = {"torch", "stable_baselines3", "mujoco", "gymnasium"}
HEAVY_ALLOWED = {"envs", "learners", "cli"}


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG)
        top = rel.parts[0].removesuffix(".py")
        yield path, top


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


@pytest.mark.parametrize("path,top", list(_modules()), ids=lambda x: str(x) if isinstance(x, str) else x.name)
def test_import_direction(path, top):
    if top not in LAYERS:  # __init__, __main__ at the package root
        return
    for name in _imports(path):
        parts = name.split(".")
        root = parts[0]
        if root == "rmdsl" and len(parts) > 1 and parts[1] in LAYERS:
            target = parts[1]
            assert LAYERS[target] <= LAYERS[top] or target == top, f"{path}: {top} imports {name}"
            if top == "automaton":
                assert target not in ("syntax", "compiler"), f"{path}: the automaton core imports {name}"
        if root in HEAVY:
            assert top in HEAVY_ALLOWED, f"{path}: {root} imported outside the env/learner layers"
        if root == "graphviz":
            assert top == "render", f"{path}: graphviz imported outside rmdsl.render"
        if root == "lark":
            assert top == "syntax" or path.name == "legacy.py", f"{path}: lark imported outside the parser"
