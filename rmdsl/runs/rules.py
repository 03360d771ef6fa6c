"""Rules of values: what a setting accepts, and the one coercion that applies a rule.

A :class:`Rule` says what a value may be: its kind (integer, real, Boolean,
text, list of integers), whether ``null`` is accepted, its range (with
finiteness for reals) or its choices. :func:`check_value` converts and
checks a value against a rule, the same way wherever it was written (a YAML
file, ``--set``, a CLI flag, a stored run):

* integers take integers, reals with an integral value (``3e6``, ``2.0``)
  and numeric text (YAML 1.1 reads ``3e6`` as a string); a non-integral value
  (``2.7``) is refused, never rounded;
* reals take integers and reals, and must be finite (``.nan``, ``1e309``
  are refused) and within their range;
* Booleans take only Booleans (``true``/``false``), not ``1`` or ``"yes"``;
* text takes text (on the command line the text as typed).

The training configuration (:mod:`rmdsl.runs.config`) declares a rule per
key; CLI flags that are not config keys (``rmc eval --episodes``, ``rmc
sweep --workers``) use rules of their own.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import yaml

from rmdsl.errors import RmdslError
from rmdsl.runs import bounded_yaml

__all__ = ["Rule", "check_value", "parse_scalar", "shown"]


@dataclass(frozen=True)
class Rule:
    """What one config key accepts.

    Attributes:
        kind: ``"int"``, ``"float"``, ``"bool"``, ``"str"`` or ``"int_list"``
            (a non-empty list of integers, each checked against the range).
        optional: ``None`` (YAML ``null``) is accepted and means "derived".
        low: The smallest valid value (``None``: unbounded).
        high: The largest valid value (``None``: unbounded).
        low_open: ``low`` itself is not valid (e.g. a learning rate > 0).
        choices: The valid values, for text and small integer sets.
        pattern: A regular expression the whole text must match.
        shown: How to name the valid values when ``pattern`` is used.
        max_len: For lists: the most items.
        why: A short reason shown with an out-of-range error.
    """

    kind: str
    optional: bool = False
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple | None = None
    pattern: re.Pattern | None = None
    shown: str = ""
    max_len: int | None = None
    why: str = ""

    def describe(self) -> str:
        """The valid values in words, e.g. ``an integer in [1, 1e12]``."""
        if self.choices is not None:
            text = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.pattern is not None:
            text = self.shown
        elif self.kind == "bool":
            text = "true or false"
        elif self.kind == "str":
            text = "a string"
        else:
            noun = {"int": "an integer", "float": "a finite number", "int_list": "a list of integers"}[self.kind]
            text = noun + _range_words(self)
            if self.kind == "int_list" and self.max_len is not None:
                text = f"a non-empty list of at most {self.max_len} integers, each{_range_words(self)}"
        return text + (" or null" if self.optional else "")


def _fmt_bound(x: float) -> str:
    if isinstance(x, float) and x.is_integer():
        x = int(x)
    if isinstance(x, int) and x >= 10**6 and str(x).rstrip("0") == "1":
        return f"1e{len(str(x)) - 1}"  # 1e12 reads better than thirteen digits
    return str(x)


def _range_words(rule: Rule) -> str:
    lo, hi = rule.low, rule.high
    if lo is not None and hi is not None:
        return f" in {'(' if rule.low_open else '['}{_fmt_bound(lo)}, {_fmt_bound(hi)}]"
    if lo is not None:
        return f" {'>' if rule.low_open else '>='} {_fmt_bound(lo)}"
    if hi is not None:
        return f" <= {_fmt_bound(hi)}"
    return ""


def shown(value: Any) -> str:
    """``repr(value)``, shortened so that a 400-digit number does not flood the terminal."""
    text = repr(value)
    return text if len(text) <= 40 else text[:30] + f"... ({len(text)} characters)"


def _bad(label: str, rule: Rule, value: Any, detail: str = "") -> RmdslError:
    """A value of the right kind outside its range: ``seed must be an integer in [0, ...], got -1``."""
    why = f" ({rule.why})" if rule.why and not detail else ""
    return RmdslError(f"{label} must be {rule.describe()}{why}, got {shown(value)}{detail}")


def _wrong_kind(label: str, rule: Rule, value: Any, detail: str = "") -> RmdslError:
    """A value of the wrong kind: ``bad value for batch_size: 'big' (expected an integer >= 1 or null)``."""
    return RmdslError(f"bad value for {label}: {shown(value)} (expected {rule.describe()}){detail}")


def _number_from_text(text: str) -> int | float | None:
    """A number written as text (``"3e6"``, ``"12"``), or ``None``: parsing, never evaluation."""
    s = text.strip()
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return None


def _as_int(label: str, rule: Rule, value: Any) -> int:
    original = value
    if isinstance(value, str):
        value = _number_from_text(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _wrong_kind(label, rule, original)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise _bad(label, rule, original)
        if not value.is_integer():
            raise _bad(label, rule, original, " (a whole number is needed; it is never rounded)")
        value = int(value)
    return value


def _in_range(label: str, rule: Rule, value: int | float, shown: Any) -> None:
    lo, hi = rule.low, rule.high
    if rule.choices is not None:
        if value not in rule.choices:
            raise _bad(label, rule, shown)
        return
    if lo is not None and (value < lo or (rule.low_open and value == lo)):
        raise _bad(label, rule, shown)
    if hi is not None and value > hi:
        raise _bad(label, rule, shown)


def check_value(value: Any, rule: Rule, label: str) -> Any:
    """Converts and checks ``value`` against ``rule`` (for CLI flags that are not config keys).

    Raises:
        RmdslError: The value is of the wrong kind or out of range (naming
            ``label``, the valid values and the value given).
    """
    if value is None:
        if rule.optional:
            return None
        raise RmdslError(f"{label} cannot be null: it must be {rule.describe()}")
    kind = rule.kind
    if kind == "bool":
        if isinstance(value, bool):
            return value
        raise _wrong_kind(label, rule, value)
    if kind == "str":
        if not isinstance(value, str):
            raise _wrong_kind(label, rule, value, "; quote it to pass text")
        if rule.choices is not None and value not in rule.choices:
            raise _bad(label, rule, value)
        if rule.pattern is not None and not rule.pattern.fullmatch(value):
            raise _bad(label, rule, value)
        return value
    if kind == "int":
        number = _as_int(label, rule, value)
        _in_range(label, rule, number, value)
        return number
    if kind == "float":
        original = value
        if isinstance(value, str):
            value = _number_from_text(value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _wrong_kind(label, rule, original)
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            raise _bad(label, rule, original) from None
        if not math.isfinite(number):
            raise _bad(label, rule, original)
        _in_range(label, rule, number, original)
        return number
    if kind == "int_list":
        if not isinstance(value, (list, tuple)):
            raise _wrong_kind(label, rule, value)
        if not value:
            raise _bad(label, rule, value)
        if rule.max_len is not None and len(value) > rule.max_len:
            raise _bad(label, rule, value, f" ({len(value)} items)")
        item_rule = Rule("int", low=rule.low, high=rule.high)
        out = []
        for i, item in enumerate(value):
            number = _as_int(f"{label}[{i}]", item_rule, item)
            _in_range(f"{label}[{i}]", item_rule, number, item)
            out.append(number)
        return out
    raise AssertionError(f"unknown rule kind {kind!r}")  # pragma: no cover


def parse_scalar(text: str) -> Any:
    """Parses a ``--set`` value as a YAML scalar or flow list (never code)."""
    try:
        value = bounded_yaml.safe_load(text)
    except RecursionError:
        raise RmdslError(f"cannot parse value {shown(text)}: nested too deeply") from None
    except (yaml.YAMLError, ValueError) as exc:
        # ValueError: an integer of thousands of digits.
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RmdslError(f"cannot parse value {shown(text)}: {detail}") from None
    if isinstance(value, str):
        # YAML 1.1 reads 3e6 as a string; numbers like that are meant as numbers.
        number = _number_from_text(value) if any(c.isdigit() for c in value) else None
        if number is not None:
            value = number
    return value
