"""The search space: which config keys a search varies, over which values, each checked by its key's rule.

A tuning file's ``space:`` maps config keys to one distribution each::

    space:
      learning_rate: {log_uniform: [1e-5, 1e-2]}      # a real, uniform in its logarithm
      tau: {uniform: [0.001, 0.05]}                   # a real, uniform (optionally step: 0.001)
      batch_size: {int: [64, 512], log: true}         # an integer (optionally log: true, or step: 32)
      net_arch: {categorical: [[64, 64], [256, 256]]} # one of these values (any key)

**Checks**, each an error at the entry's ``file:line:col``: the key is a
config key (the closest one suggested) that a trial may vary (not one the
search fixes per run, such as ``seed`` or ``total_steps``, nor the
evaluation settings trials are compared by); the distribution fits the
key's kind (``uniform`` and ``log_uniform`` for real keys, ``int`` for
integer keys, ``categorical`` for any); every bound and choice meets the
key's rule, exactly as a ``--set`` value would (``learning_rate`` in (0, 1],
an integer never rounded); ``low < high``; a logarithmic range starts above
0; choices are distinct.

A dimension is plain data. Optuna sees categorical choices as their labels
(:meth:`Dimension.labels`): the values themselves where Optuna can store
them (numbers, text, Booleans, null), else their YAML text
(``[64, 64]``); :meth:`Dimension.value` maps a label back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

from rmdsl.errors import RmdslError, did_you_mean
from rmdsl.runs.config import RULES, check_key, coerce
from rmdsl.runs.rules import shown
from rmdsl.sweep.marked_yaml import Node
from rmdsl.sweep.study import GRID_KEYS

__all__ = ["DISTRIBUTIONS", "FIXED_KEYS", "Dimension", "read_space"]

DISTRIBUTIONS = ("log_uniform", "uniform", "int", "categorical")
#: Keys a trial may not vary -> why (besides the study's grid keys).
FIXED_KEYS = {
    **GRID_KEYS,
    "total_steps": "every trial trains the search's steps: (one budget, so trials compare)",
    "seed": "trials run on the search's seeds: (the same for every trial, so trials compare)",
    "eval_every": "trials are compared at their evaluations: put eval_every in set:",
    "eval_episodes": "trials are compared by their evaluations: put eval_episodes in set:",
    "progress": "search runs log to files",
    "stop_when_solved": "it decides when a run stops, not how it learns (with objective solved the search stops a "
                        "run at its first solved evaluation itself)",
}
#: Options a distribution may take besides its range.
OPTIONS = {"log_uniform": (), "uniform": ("step",), "int": ("log", "step"), "categorical": ()}


@dataclass(frozen=True)
class Dimension:
    """One key of the search space.

    Attributes:
        key: The config key.
        kind: ``log_uniform``, ``uniform``, ``int`` or ``categorical``.
        low: The smallest value (not for ``categorical``).
        high: The largest value (not for ``categorical``).
        log: Sampled uniformly in its logarithm (``log_uniform``, or ``int`` with ``log: true``).
        step: The spacing of the values (``int`` and ``uniform``), or ``None``.
        choices: The values of a ``categorical`` dimension, each met the key's rule.
        line: Where it is written in the tuning file.
    """

    key: str
    kind: str
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple = ()
    line: int = 0

    def labels(self) -> tuple:
        """The choices as Optuna stores them (see the module docstring)."""
        return tuple(_label(c) for c in self.choices)

    def value(self, param: Any) -> Any:
        """The config value of Optuna's parameter ``param`` (a categorical label mapped back).

        Raises:
            RmdslError: A label that is none of the choices (a storage written by another space).
        """
        if self.kind != "categorical":
            return int(param) if self.kind == "int" else float(param)
        for choice, label in zip(self.choices, self.labels()):
            if label == param and type(label) is type(param):
                return choice
        raise RmdslError(f"{self.key}: {shown(param)} is none of the choices {list(self.labels())}")

    def param(self, value: Any) -> Any:
        """Optuna's parameter for the config value ``value`` (its label for a categorical)."""
        return _label(value) if self.kind == "categorical" else value

    def contains(self, value: Any) -> bool:
        """Whether ``value`` (already checked by the key's rule) lies in the dimension."""
        if self.kind == "categorical":
            return value in self.choices
        return self.low <= value <= self.high

    def describe(self) -> str:
        """The dimension in its tuning-file form, e.g. ``int [64, 512] log``."""
        if self.kind == "categorical":
            return "categorical " + yaml.safe_dump(list(self.choices), default_flow_style=True).strip()
        extra = (" log" if self.log and self.kind == "int" else "") + (f" step {self.step:g}" if self.step else "")
        return f"{self.kind} [{self.low:g}, {self.high:g}]{extra}"

    def corners(self) -> tuple:
        """The values that bound it (both ends, or every choice): what a parse-time check tries."""
        return self.choices if self.kind == "categorical" else (self.low, self.high)


def _label(value: Any) -> Any:
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return yaml.safe_dump(value, default_flow_style=True).strip()


def read_space(node: Node, fixed: dict[str, int]) -> tuple[Dimension, ...]:
    """``space:``: one distribution per config key (see the module docstring).

    Args:
        node: The ``space`` mapping.
        fixed: Keys the tuning file's ``set`` (or its method's) fixes -> their line.

    Raises:
        SourceError: At the offending entry.
    """
    if node.kind != "mapping":
        raise node.error("space: maps config keys to distributions, e.g. space: {learning_rate: {log_uniform: [1e-5, 1e-2]}}")
    out = []
    for key, key_node, value in node.items():
        try:
            check_key(key)
        except RmdslError as exc:
            raise key_node.error(str(exc)) from None
        if key in FIXED_KEYS:
            raise key_node.error(f"{key} cannot be searched: {FIXED_KEYS[key]}")
        if key not in RULES:  # a removed key (n_envs)
            raise key_node.error(f"{key} is not a setting any more")
        if key in fixed:
            raise key_node.error(f"{key} is searched here and fixed by set: on line {fixed[key]}; keep one")
        out.append(_dimension(key, value))
    if not out:
        raise node.error("space: names at least one config key to search")
    return tuple(out)


def _dimension(key: str, node: Node) -> Dimension:
    hint = ("a distribution is {log_uniform: [LOW, HIGH]}, {uniform: [LOW, HIGH]}, {int: [LOW, HIGH]} "
            "(with log: true or step: N) or {categorical: [A, B, ...]}")
    if node.kind != "mapping":
        raise node.error(f"{key}: give a distribution, e.g. {{log_uniform: [1e-5, 1e-2]}}", hint=hint)
    entries = list(node.items())
    kinds = [(name, k, v) for name, k, v in entries if name in DISTRIBUTIONS]
    if len(kinds) != 1:
        what = "no distribution" if not kinds else f"{len(kinds)} distributions ({', '.join(n for n, _, _ in kinds)})"
        raise node.error(f"{key}: {what}; give one of {', '.join(DISTRIBUTIONS)}", hint=hint)
    kind, kind_node, range_node = kinds[0]
    options: dict[str, Node] = {}
    for name, k, v in entries:
        if name == kind:
            continue
        if name in DISTRIBUTIONS or name not in OPTIONS[kind]:
            allowed = OPTIONS[kind]
            offer = f"; {kind} takes {', '.join(allowed)}" if allowed else f"; {kind} takes no options"
            raise k.error(f"{key}: unknown option {name!r}{did_you_mean(name, allowed, '; ') if allowed else ''}{offer}")
        options[name] = v
    rule = RULES[key]
    if kind == "categorical":
        return Dimension(key, kind, choices=_choices(key, range_node), line=node.line)
    wanted = "int" if kind == "int" else "float"
    if rule.kind != wanted:
        use = {"int": "int: [LOW, HIGH]", "float": "log_uniform: or uniform: [LOW, HIGH]"}.get(rule.kind, "categorical: [...]")
        raise kind_node.error(f"{key} takes {rule.describe()}: {kind} does not fit it; use {use}")
    low, high = _bounds(key, range_node)
    log = kind == "log_uniform"
    if "log" in options:
        log = options["log"].value()
        if not isinstance(log, bool):
            raise options["log"].error(f"{key}: log is true or false, got {shown(log)}")
    if log and low <= 0:
        raise range_node.error(f"{key}: a logarithmic range needs a low above 0, got {low:g}")
    step = None
    if "step" in options:
        step = _step(key, options["step"], kind, low, high)
        if log:
            raise options["step"].error(f"{key}: step and a logarithmic range do not go together (Optuna samples one or the other)")
    return Dimension(key, kind, low, high, log, step, line=node.line)


def _bounds(key: str, node: Node) -> tuple:
    items = node.sequence()
    if len(items) != 2:
        raise node.error(f"{key}: a range is [LOW, HIGH], two values; got {len(items)}")
    low, high = (_checked(key, item) for item in items)
    if low is None or high is None:
        raise node.error(f"{key}: a range's ends are numbers, not null (put null among categorical: choices)")
    if not low < high:
        raise node.error(f"{key}: the range [{low:g}, {high:g}] is empty or one value; low must be below high "
                         "(a value that does not vary belongs in set:)")
    return low, high


def _checked(key: str, node: Node) -> Any:
    """One value of ``key``, by its rule, as ``--set`` checks it (errors at the value)."""
    try:
        return coerce(key, node.value(), label=key)
    except RmdslError as exc:
        raise node.error(str(exc)) from None


def _step(key: str, node: Node, kind: str, low, high):
    value = node.value()
    ok = (isinstance(value, int) if kind == "int" else isinstance(value, (int, float))) and not isinstance(value, bool)
    if not ok or value <= 0 or value > high - low:
        what = "a whole number" if kind == "int" else "a number"
        raise node.error(f"{key}: step must be {what} in (0, {high - low:g}] (the range's width), got {shown(value)}")
    return value


def _choices(key: str, node: Node) -> tuple:
    items = node.sequence()
    if len(items) < 2:
        raise node.error(f"{key}: categorical: lists at least two values (one value belongs in set:)")
    out, where = [], {}
    for item in items:
        value = _checked(key, item)
        label = _label(value)
        seen = where.get((type(label), label))
        if seen is not None:
            raise item.error(f"{key}: {shown(value)} is listed twice (first on line {seen})")
        where[(type(label), label)] = item.line
        out.append(value)
    return tuple(out)
