"""rmdsl: reward machines from a declarative task language, for RL.

The public API::

    import rmdsl
    m = rmdsl.compile_formula("F(a & X F b) & G !c")
    m.accepts([{"a"}, set(), {"b"}])
    task = rmdsl.load_task("tasks/half_cheetah/task1.rm")
    rmdsl.equivalent(task.machine, rmdsl.load_legacy("legacy.txt"), rename={"c": "at_b"})

``import rmdsl`` imports :mod:`rmdsl.render`, so in a Jupyter notebook a
machine or compiled task shows as its diagram (needs Graphviz's ``dot``;
without it, the text ``repr``).
"""

import importlib.abc
import importlib.util
import sys

import rmdsl.render  # noqa: F401  # installs the notebook display: machines show as diagrams in Jupyter
from rmdsl.automaton.equivalence import Difference, equivalent, find_difference, rename_machine
from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.automaton.minimize import minimize
from rmdsl.compiler.formula import compile_formula
from rmdsl.compiler.legacy import load_legacy, to_legacy
from rmdsl.compiler.task import Task, load_task, parse_and_compile
from rmdsl.errors import MachineError, RmdslError, SourceError

__version__ = "0.1.0"

__all__ = [
    "Difference",
    "Edge",
    "Guard",
    "MachineError",
    "Reward",
    "RewardMachine",
    "RmdslError",
    "SourceError",
    "Task",
    "compile_formula",
    "equivalent",
    "find_difference",
    "load_legacy",
    "load_task",
    "make_env",
    "minimize",
    "parse_and_compile",
    "rename_machine",
    "to_legacy",
]


def _register_gymnasium_ids() -> None:
    # `import rmdsl` makes gymnasium.make("rmdsl/HalfCheetah-Task1-v0") work;
    # without Gymnasium installed the compiler still works on its own.
    try:
        import rmdsl.envs.registration  # noqa: F401
    except ImportError:  # pragma: no cover - Gymnasium is an optional dependency
        pass


class _RegisterWithGymnasium(importlib.abc.MetaPathFinder):
    """Registers rmdsl's ids the moment Gymnasium is imported, so ``import rmdsl`` need not import it.

    The run layer and reports (``rmdsl.runs``, ``rmdsl.report``) import no
    Gymnasium; ``import gymnasium`` before or after ``import rmdsl`` still
    finds the ids registered.
    """

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)  # once: the import below must not come back here
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            _register_gymnasium_ids()

        spec.loader.exec_module = exec_module
        return spec


if "gymnasium" in sys.modules:
    _register_gymnasium_ids()
else:
    sys.meta_path.insert(0, _RegisterWithGymnasium())


def make_env(*args, **kwargs):
    """Builds a task's reward-machine environment (see :func:`rmdsl.envs.make_env`)."""
    from rmdsl.envs import make_env as _make_env

    return _make_env(*args, **kwargs)
