"""rmdsl: reward machines from a declarative task language, for RL.

The public API::

    import rmdsl
    m = rmdsl.compile_formula("F(a & X F b) & G !c")
    m.accepts([{"a"}, set(), {"b"}])
    task = rmdsl.load_task("tasks/half_cheetah/task1.rm")
    rmdsl.equivalent(task.machine, rmdsl.load_legacy("legacy.txt"), rename={"c": "at_b"})
"""

from rmdsl.automaton.equivalence import Difference, equivalent, find_difference, rename_machine
from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.automaton.minimize import minimize
from rmdsl.compiler.formula import compile_formula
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
    "load_task",
    "minimize",
    "parse_and_compile",
    "rename_machine",
]
