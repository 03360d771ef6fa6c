"""Imports go one way, along an explicit table of allowed edges, and private names stay private.

The graph (``a <- b``: ``b`` may import ``a``; transitively, so ``cli`` may
import ``compiler``)::

    {syntax, automaton} <- compiler <- {render, envs, runs} <- learners <- sweep <- tune <- cli
    runs <- report <- tune

Modules at the top of the package, :data:`BASE` (``errors``, ``resources``,
``extras``, ``fileio``), are usable from every layer and import only each
other. The package's ``__init__`` is the public façade (it may import the
layers below ``learners``, which the CLI may import back for
``__version__``); ``__main__`` runs the CLI. Siblings (``syntax`` and
``automaton``, ``render`` and ``envs``) do not import each other.

Third-party packages: torch, stable-baselines3, MuJoCo and Gymnasium appear
only in the env, learner and CLI layers, graphviz only in ``render``, lark
only in ``syntax``.

Private names: no module imports a ``_name`` (or a ``_module``) of another
package, and no module reads ``obj._name`` where ``_name`` is defined only in
*other* rmdsl modules (reading another class's private attribute, or a
private helper of another module through the module). ``self``, ``cls`` and
``super()`` are exempt: they are the class's own.

Every import counts: ``import`` and ``from`` statements, absolute and
relative, at module level and inside functions, and string constants naming
an rmdsl module (what ``importlib.import_module`` and Gymnasium entry points
take). The checker works on source text, so the tests below plant violations
in copies of the tree and check that they are reported.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "rmdsl"

#: Top-level modules usable from everywhere; they import only each other.
BASE = frozenset({"errors", "resources", "extras", "fileio", "locks"})
#: Package -> the packages it imports directly (besides :data:`BASE`).
DIRECT = {
    "syntax": frozenset(),
    "automaton": frozenset(),
    "compiler": frozenset({"syntax", "automaton"}),
    "render": frozenset({"compiler"}),
    "envs": frozenset({"compiler"}),
    "runs": frozenset({"compiler"}),  # configs, names, run directories; no torch, Gymnasium, JAX or Ray
    "learners": frozenset({"render", "envs", "runs"}),
    "report": frozenset({"runs"}),  # reads run directories; no torch
    "sweep": frozenset({"learners"}),
    "tune": frozenset({"sweep", "report"}),  # Optuna searches; trials are sweep jobs, figures are report's
    "cli": frozenset({"sweep", "report", "tune", "rmdsl"}),
    "rmdsl": frozenset({"render", "envs"}),  # the façade: rmdsl/__init__.py
    "__main__": frozenset({"cli"}),
}
HEAVY = {"torch", "stable_baselines3", "mujoco", "gymnasium"}
HEAVY_ALLOWED = {"envs", "learners", "sweep", "cli"}
#: Third-party package -> the units that may import it (and single modules, by name).
CONFINED = {
    "graphviz": {"render"},
    "lark": {"syntax"},
    "ray": {"sweep"},
    "matplotlib": {"report"},
    "jax": {"learners"},
    "sbx": {"learners"},
    "flax": {"learners"},
    "optax": {"learners"},
    "optuna": {"tune"},
}

#: Violations in the tree that are known, each with the reason it stays for now.
#: An entry that no longer matches fails the test too, so the list only shrinks.
KNOWN = {
    "rmdsl.envs.adapters reads ._get_obs, private to rmdsl.envs.maze, rmdsl.envs.point_mass":
        "Gymnasium's MuJoCo envs give the observation of a state set by set_state only through their "
        "private _get_obs, and the point mass and the mazes mirror that name so that one call serves all",
    "rmdsl.envs.adapters reads ._get_reset_info, private to rmdsl.envs.maze, rmdsl.envs.point_mass":
        "as _get_obs: Gymnasium's MuJoCo envs name it so",
    "rmdsl.learners.hrm.learner reads ._on_step, private to rmdsl.learners.callbacks, rmdsl.learners.demo_cloning, "
    "rmdsl.learners.obs_normalization":
        "the option model's own per-step hook (SB3's OffPolicyAlgorithm._on_step: DQN's target copies and ε), "
        "which HRM's loop calls as SB3's collect_rollouts does; the callbacks define SB3's BaseCallback hook "
        "of the same name, a different method",
}

_MODULE_STRING = re.compile(r"rmdsl(?:\.[A-Za-z_]\w*)+(?::[A-Za-z_][\w.]*)?")


def _closure(direct: Mapping[str, frozenset[str]]) -> dict[str, frozenset[str]]:
    out = {}
    for unit in direct:
        seen: set[str] = set()
        todo = list(direct[unit])
        while todo:
            u = todo.pop()
            if u not in seen:
                seen.add(u)
                todo.extend(direct.get(u, ()))
        out[unit] = frozenset(seen)
    return out


ALLOWED = _closure(DIRECT)


@dataclass(frozen=True)
class Module:
    """One module of the tree: its dotted name, whether it is a package's ``__init__``, its source."""

    name: str
    is_package: bool
    source: str

    @property
    def unit(self) -> str:
        """The layer it belongs to: ``compiler`` for ``rmdsl.compiler.task``, ``rmdsl`` for the façade."""
        parts = self.name.split(".")
        return parts[1] if len(parts) > 1 else "rmdsl"


def read_tree(root: Path = PKG) -> dict[str, Module]:
    """Every module under ``root`` (a package directory), by dotted name."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = [root.name, *path.relative_to(root).with_suffix("").parts]
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        name = ".".join(parts)
        out[name] = Module(name, is_package, path.read_text(encoding="utf-8"))
    return out


@dataclass(frozen=True)
class Import:
    module: str  # absolute dotted module
    name: str | None  # the name taken by `from module import name`
    line: int


def imports(module: Module, tree: Mapping[str, Module]) -> Iterator[Import]:
    """Every import of ``module``: statements (any level, relative resolved) and module-naming strings."""
    package = module.name.split(".") if module.is_package else module.name.split(".")[:-1]
    for node in ast.walk(ast.parse(module.source)):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield Import(a.name, None, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if node.level - 1 >= len(package):
                    raise ValueError(f"{module.name}:{node.lineno}: relative import beyond the top package")
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                yield Import(target, a.name, node.lineno)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _MODULE_STRING.fullmatch(node.value):
            target = node.value.split(":")[0]
            if target in tree:  # a real module, not e.g. a file name such as "rmdsl.lark"
                yield Import(target, None, node.lineno)


def _unit_of(imp: Import, tree: Mapping[str, Module]) -> str:
    parts = imp.module.split(".")
    if len(parts) > 1:
        return parts[1]
    if imp.name and f"rmdsl.{imp.name}" in tree:  # from rmdsl import errors
        return imp.name
    return "rmdsl"  # a name of the façade


def _is_private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _private_definitions(source: str) -> tuple[set[str], set[str]]:
    """Private names a module defines: ``(all of them, those defined in a class body)``.

    All: defs, classes, assignments (also to attributes such as ``self._x``).
    In a class body: its methods and class-level fields, what any instance of
    the class has, whoever holds it.
    """
    every, in_class = set(), set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            every.add(node.name)
        elif isinstance(node, (ast.Name, ast.Attribute)) and isinstance(node.ctx, ast.Store):
            every.add(node.id if isinstance(node, ast.Name) else node.attr)
        if isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                    in_class.add(item.name)
                targets = item.targets if isinstance(item, ast.Assign) else [getattr(item, "target", None)]
                in_class |= {t.id for t in targets if isinstance(t, ast.Name)}
    return {n for n in every if _is_private(n)}, {n for n in in_class if _is_private(n)}


def _on_self(node: ast.expr) -> bool:
    """Whether ``node`` is ``self``/``cls``, or an attribute chain from them (``self.labeller``)."""
    while isinstance(node, ast.Attribute):
        node = node.value
    return isinstance(node, ast.Name) and node.id in ("self", "cls")


def _private_reads(source: str) -> Iterator[tuple[str, ast.expr]]:
    """``(name, obj)`` of each ``obj._name`` read, except on ``self``, ``cls`` and ``super()``."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and _is_private(node.attr) and isinstance(node.ctx, ast.Load):
            v = node.value
            if isinstance(v, ast.Name) and v.id in ("self", "cls"):
                continue
            if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id == "super":
                continue
            yield node.attr, v


def check_tree(tree: Mapping[str, Module]) -> list[str]:
    """Every violation of the rules in the module docstring, one line each (without line numbers)."""
    problems: list[str] = []
    defined, in_classes = {}, {}
    for name, m in tree.items():
        defined[name], in_classes[name] = _private_definitions(m.source)
    for name, module in sorted(tree.items()):
        own = module.unit
        if own not in ALLOWED and own not in BASE:
            problems.append(f"{name} is in {own!r}, which the layering table does not know")
            continue
        for imp in imports(module, tree):
            root = imp.module.split(".")[0]
            if root == "rmdsl":
                target = _unit_of(imp, tree)
                if target == own:
                    continue
                if own in BASE:
                    ok = target in BASE
                else:
                    ok = target in BASE or target in ALLOWED[own]
                if not ok:
                    problems.append(f"{name} ({own}) imports {imp.module} ({target})")
                private = [p for p in imp.module.split(".") if _is_private(p)]
                if imp.name and _is_private(imp.name):
                    problems.append(f"{name} imports the private name {imp.name} of {imp.module}")
                elif private:
                    problems.append(f"{name} imports the private module {imp.module}")
            elif root in HEAVY and own not in HEAVY_ALLOWED:
                problems.append(f"{name} imports {root} outside the env, learner and CLI layers")
            elif root in CONFINED and own not in CONFINED[root] and name not in CONFINED[root]:
                problems.append(f"{name} imports {root}, confined to {sorted(CONFINED[root])}")
        for attr, obj in _private_reads(module.source):
            # `self.labeller._x` is another object's attribute: only a class of
            # this module can make it ours, not this module's own `self._x`.
            if attr in (in_classes[name] if _on_self(obj) else defined[name]):
                continue
            owners = sorted(n for n, names in defined.items() if attr in names)
            if owners:
                problems.append(f"{name} reads .{attr}, private to {', '.join(owners)}")
    return sorted(set(problems))


# ------------------------------------------------------------------ the real tree


def test_the_tree_follows_the_layering():
    problems = check_tree(read_tree())
    unexplained = [p for p in problems if p not in KNOWN]
    assert not unexplained, "\n".join(unexplained)
    stale = [k for k in KNOWN if k not in problems]
    assert not stale, f"fixed, so remove from KNOWN: {stale}"


# ------------------------------------------------------------------ planted violations


@pytest.fixture(scope="module")
def real():
    return read_tree()


def _planted(real, name: str, extra: str, *, is_package: bool = False) -> list[str]:
    tree = dict(real)
    old = tree.get(name)
    source = (old.source if old else '"""planted"""\n') + "\n" + extra + "\n"
    tree[name] = Module(name, old.is_package if old else is_package, source)
    return [p for p in check_tree(tree) if p not in KNOWN]


@pytest.mark.parametrize(
    "name, extra, expected",
    [
        # The example: a relative import upwards, once missed.
        ("rmdsl.automaton.bdd", "from ..learners import config", "rmdsl.automaton.bdd (automaton) imports rmdsl.learners"),
        ("rmdsl.automaton.bdd", "def f():\n    from rmdsl.compiler import task", "imports rmdsl.compiler (compiler)"),
        ("rmdsl.automaton.bdd", "from ..syntax import ast", "(automaton) imports rmdsl.syntax (syntax)"),  # siblings
        ("rmdsl.automaton.bdd", "import rmdsl.envs.wrapper", "imports rmdsl.envs.wrapper (envs)"),
        ("rmdsl.automaton.bdd", "import rmdsl", "imports rmdsl (rmdsl)"),  # the façade pulls in everything
        ("rmdsl.render.graphviz_render", "from rmdsl.envs import make_env", "(render) imports rmdsl.envs (envs)"),
        ("rmdsl.envs.wrapper", "from .. import render", "(envs) imports rmdsl (render)"),
        ("rmdsl.compiler.task", "import importlib\nimportlib.import_module('rmdsl.runs.config')", "imports rmdsl.runs.config"),
        ("rmdsl.errors", "from rmdsl.syntax import ast", "rmdsl.errors (errors) imports rmdsl.syntax"),
        ("rmdsl.compiler.task", "def f():\n    import torch", "imports torch outside"),
        ("rmdsl.envs.wrapper", "import graphviz", "imports graphviz, confined"),
        ("rmdsl.compiler.task", "from lark import Lark", "imports lark, confined"),
        ("rmdsl.envs.labelling", "from rmdsl.compiler.predicates import _children", "imports the private name _children"),
        ("rmdsl.envs.labelling", "from ..compiler.predicates import _children", "imports the private name _children"),
        ("rmdsl.cli.check_cmd", "import rmdsl.learners._hidden", "imports the private module rmdsl.learners._hidden"),
        ("rmdsl.envs.wrapper", "def f(self):\n    return self.labeller._compares", "reads ._compares, private to rmdsl.envs.labelling"),
        ("rmdsl.cli.check_cmd", "from rmdsl.compiler import predicates\npredicates._depth", "reads ._depth, private to rmdsl.compiler.predicates"),
        ("rmdsl.newlayer.mod", "x = 1", "rmdsl.newlayer.mod is in 'newlayer'"),
    ],
)
def test_a_planted_violation_is_reported(real, name, extra, expected):
    problems = _planted(real, name, extra)
    assert any(expected in p for p in problems), problems


@pytest.mark.parametrize(
    "name, extra",
    [
        ("rmdsl.cli.check_cmd", "from rmdsl.compiler import task"),  # skipping layers downwards
        ("rmdsl.learners.training", "from rmdsl.render import graphviz_render"),
        ("rmdsl.syntax.parser", "from ..errors import SourceError"),
        ("rmdsl.fileio", "from . import errors"),
        ("rmdsl.compiler.task", "from .predicates import _children"),  # private within its package
        ("rmdsl.envs.wrapper", "def f(other):\n    return other._steps"),  # its own attribute
        ("rmdsl.learners.crm_ppo", "def f():\n    return super()._setup_model()"),
        ("rmdsl.cli.check_cmd", "from rmdsl import __version__"),
    ],
)
def test_allowed_imports_pass(real, name, extra):
    assert _planted(real, name, extra) == []


def test_relative_imports_resolve_from_packages_and_modules(real):
    init = Module("rmdsl.envs", True, "from . import wrapper\nfrom .. import errors\nfrom ..compiler.task import Task")
    mod = Module("rmdsl.envs.vec", False, "from . import wrapper\nfrom .. import errors\nfrom ..compiler.task import Task")
    for m in (init, mod):
        got = [(i.module, i.name) for i in imports(m, real)]
        assert got == [("rmdsl.envs", "wrapper"), ("rmdsl", "errors"), ("rmdsl.compiler.task", "Task")]
    with pytest.raises(ValueError, match="beyond the top package"):
        list(imports(Module("rmdsl.errors", False, "from .. import x"), real))


def test_the_run_layer_and_reports_import_no_heavy_package():
    """``rmdsl.runs`` and ``rmdsl.report`` in a fresh interpreter: no torch, Gymnasium, JAX or Ray loaded."""
    import subprocess
    import sys

    code = ("import sys, rmdsl.runs.config, rmdsl.runs.names, rmdsl.runs.presets, rmdsl.runs.run_dir, "
            "rmdsl.runs.stored, rmdsl.runs.checkpoint_manifest, rmdsl.report, rmdsl.report.build, rmdsl.report.runs, "
            "rmdsl.report.summary, rmdsl.report.curves; "
            "print(sorted(m for m in ('torch', 'gymnasium', 'jax', 'ray', 'stable_baselines3', 'mujoco', 'sbx') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=PKG.parent)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_gymnasium_ids_are_registered_whichever_is_imported_first():
    import subprocess
    import sys

    for code in ("import rmdsl, gymnasium as gym; print(gym.spec('rmdsl/Point1D-Task1-v0').id)",
                 "import gymnasium as gym, rmdsl; print(gym.spec('rmdsl/Point1D-Task1-v0').id)",
                 "import rmdsl.runs.config, stable_baselines3, gymnasium as gym; print(gym.spec('rmdsl/Ant-Task1-v0').id)"):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=PKG.parent)
        assert out.returncode == 0 and out.stdout.strip().startswith("rmdsl/"), code + out.stderr
