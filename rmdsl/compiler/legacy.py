"""Reading and writing the text format of the original reward-machine code.

The original code (Toro Icarte et al., github.com/RToroIcarte/reward_machines;
the library's copy is indexed as ``RodrigoToroIcarte/reward_machines``) keeps
one reward machine per text file::

    0      # initial state
    [2]    # terminal state
    (0,0,'!e&!n',ConstantRewardFunction(0))
    (0,1,'e&!n',ConstantRewardFunction(0))
    (1,2,'g&!n',ConstantRewardFunction(1))

This module builds machines from such files, parsed (never evaluated) by
:mod:`rmdsl.syntax.legacy_parser`, and writes machines back in the same format.

What the original code does (what this module reproduces)
---------------------------------------------------------
From ``reward_machines/reward_machines/reward_machine.py`` (commit 16e41f3):

* ``_load_reward_machine`` evals line 1 (initial state), line 2 (the list of
  terminal states) and each further line as a tuple ``(u1, u2, dnf, rf)``.
  Edges leaving a terminal state are skipped; targets that are terminal are
  all replaced by one terminal id ``-1``. Transitions are stored as
  ``delta_u[u1][dnf] = u2`` and ``delta_r[u1][dnf] = rf``: a dict keyed by the
  guard *string*, so a repeated ``(u1, dnf)`` overwrites the earlier target and
  reward but keeps the earlier position (Python dicts keep insertion order).
* ``_compute_next_state`` scans ``delta_u[u1].items()`` in that order and takes
  the **first** guard that holds (``# at most one formula should be
  satisfied``; nothing enforces it). If none holds it returns the terminal id
  ``-1`` with phi ``"no formula"``; ``_get_reward`` then gives **reward 0**
  (``# NOTE: if the agent falls from the reward machine ... reward of zero``)
  and ``step`` reports ``done``. That is the *fall-off*:
  :func:`rmdsl.automaton.raw.to_machine` with ``legacy_semantics=True`` models
  it with a terminal state named ``fall-off``.
* A non-terminal state without outgoing edges (or an initial state that is
  terminal) makes ``delta_u[u1]`` raise ``KeyError`` when reached; such files
  are refused here.

From ``reward_machines/reward_machines/reward_machine_utils.py``:
``evaluate_dnf(formula, true_props)`` splits on ``"|"`` (any part true), then
on ``"&"`` (all parts true), then strips one leading ``"!"`` at a time
(negation); the base cases are ``"True"``, ``"False"`` and otherwise
``formula in true_props``. There are no parentheses and no whitespace
stripping. ``rm_environment.py`` passes ``true_props = env.get_events()``, a
*string* of one-letter events (e.g. ``envs/mujoco_rm/half_cheetah_environment.py``
builds ``events += 'a'``), so ``in`` is a substring test: propositions are
single letters. Guards here therefore accept exactly single letters,
``True``, ``False``, ``!``, ``&`` and ``|`` (``|`` binding weakest), and refuse
parentheses, whitespace, multi-letter names and empty parts, which the
original would silently mis-evaluate.

Reward functions (``reward_machines/reward_machines/reward_functions.py``; that
file is not in the library's index of the original repository, its classes
were read from several forks that carry it unchanged). ``get_reward(s_info)``
receives the env's ``info`` dict:

* ``ConstantRewardFunction(c)`` returns ``c``.
* ``RewardControl()`` returns ``s_info['reward_ctrl']`` (the control cost,
  negative).
* ``RewardForward()`` returns ``s_info['reward_run'] + s_info['reward_ctrl']``.
* ``RewardBackwards()`` returns ``-s_info['reward_run'] + s_info['reward_ctrl']``.

The original ran on gym's ``HalfCheetah-v3`` (``reward_run``,
``reward_ctrl = -ctrl_cost``). Gymnasium's ``HalfCheetah-v5`` renamed
``info["reward_run"]`` to ``info["reward_forward"]`` (see its changelog in
``gymnasium/envs/mujoco/half_cheetah_v5.py``) and keeps ``reward_ctrl``, so
the functions map to the linear rewards ``c``, ``reward_ctrl``,
``reward_forward + reward_ctrl`` and ``-reward_forward + reward_ctrl``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.automaton.raw import FALL_OFF_STATE, Finding, RawEdge, RawMachine, lint, to_machine
from rmdsl.errors import RmdslError, SourceError, Span
from rmdsl.syntax.legacy_parser import LegacyFile, LegacyValue, parse_legacy_file, parse_legacy_guard
from rmdsl.syntax.parser import read_source

__all__ = [
    "LEGACY_REWARDS",
    "lint_legacy",
    "load_legacy",
    "parse_legacy",
    "to_legacy",
]

#: The reward functions of the original code, as linear rewards over the
#: Gymnasium v5 ``info`` keys (``reward_run`` of gym v3 is ``reward_forward``).
LEGACY_REWARDS: dict[str, Reward] = {
    "RewardControl": Reward.of(0.0, {"reward_ctrl": 1.0}),
    "RewardForward": Reward.of(0.0, {"reward_forward": 1.0, "reward_ctrl": 1.0}),
    "RewardBackwards": Reward.of(0.0, {"reward_forward": -1.0, "reward_ctrl": 1.0}),
}
#: State ids are small integers; longer literals are refused before ``int()``.
_MAX_STATE_DIGITS = 9
_CONSTANT = "ConstantRewardFunction"
_SUPPORTED = "ConstantRewardFunction(c), RewardControl(), RewardForward(), RewardBackwards()"


# ---------------------------------------------------------------- reading
@dataclass
class _Written:
    """One edge line as written."""

    source: int
    target: int
    guard_text: str
    guard: Guard
    reward: Reward
    span: Span
    target_span: Span


class _Reader:
    """Builds the raw machine of one parsed file, checking what its values mean."""

    def __init__(self, parsed: LegacyFile) -> None:
        self.parsed = parsed
        self.text = parsed.text
        self.filename = parsed.filename
        self.letters: set[str] = set()

    def error(self, span: Span | None, message: str, hint: str | None = None) -> SourceError:
        return SourceError(message, text=self.text, filename=self.filename, span=span, hint=hint)

    # -- values
    def state_id(self, value: LegacyValue, what: str) -> int:
        span = value.span
        if value.kind == "number":
            raw = value.text
            if re.fullmatch(r"[0-9]+", raw):
                if len(raw) > _MAX_STATE_DIGITS:
                    # int() of a huge literal is slow and, past 4300 digits, a ValueError.
                    shown = raw if len(raw) <= 12 else f"{raw[:12]}..."
                    raise self.error(
                        span, f"{what} {shown} ({len(raw)} digits): state ids have at most {_MAX_STATE_DIGITS} digits"
                    )
                if len(raw) > 1 and raw[0] == "0":
                    raise self.error(span, f"{what} {raw}: leading zeros are not allowed in integers")
                return int(raw)
            if re.fullmatch(r"[+-][0-9]+", raw):
                raise self.error(
                    span,
                    f"{what} {raw}: state ids must be non-negative integers",
                    hint="the original code reserves -1 for its terminal state",
                )
            raise self.error(span, f"{what} {raw}: state ids must be integers")
        shown = value.text if value.kind in ("string", "name") else "a call"
        raise self.error(span, f"{what} {shown}: state ids must be integers")

    def guard(self, value: LegacyValue) -> tuple[str, Guard]:
        if value.kind != "string":
            raise self.error(value.span, "the guard must be a quoted string, such as 'a&!b'")
        cubes: list[Guard] = []
        for conj in parse_legacy_guard(value, self.text, self.filename):
            lits: list[Guard] = []
            for lit in conj:
                if lit.atom in ("True", "False"):
                    g = Guard.true() if lit.atom == "True" else Guard.false()
                else:
                    self.letters.add(lit.atom)
                    g = Guard.var(lit.atom)
                lits.append(~g if lit.negated else g)
            cubes.append(Guard.all_of(lits))
        return value.text[1:-1], Guard.any_of(cubes)

    def reward(self, value: LegacyValue) -> Reward:
        if value.kind != "call":
            raise self.error(value.span, f"the reward must be a reward function call, one of {_SUPPORTED}")
        name, args = value.text, value.args
        if name == _CONSTANT:
            if len(args) != 1 or args[0].kind != "number":
                raise self.error(value.span, f"{_CONSTANT} takes exactly one number, e.g. {_CONSTANT}(1)")
            number = float(args[0].text)
            if not math.isfinite(number):
                raise self.error(args[0].span, "the reward constant is not a finite number")
            return Reward.of(number)
        if name in LEGACY_REWARDS:
            if args:
                raise self.error(args[0].span, f"{name}() takes no arguments")
            return LEGACY_REWARDS[name]
        raise self.error(value.name_span, f"unknown reward function {name!r}", hint=f"supported: {_SUPPORTED}")

    # -- the file
    def read(self) -> tuple[RawMachine, list[Finding]]:
        parsed = self.parsed
        initial = self.state_id(parsed.initial, "initial state")
        terminal: set[int] = set()
        for v in parsed.terminals:
            terminal.add(self.state_id(v, "terminal state"))
        written: list[_Written] = []
        for e in parsed.edges:
            u1 = self.state_id(e.source, "state")
            u2 = self.state_id(e.target, "state")
            text, guard = self.guard(e.guard)
            reward = self.reward(e.reward)
            written.append(_Written(u1, u2, text, guard, reward, e.span, e.target.span))

        # The original's dict: a repeated (u1, guard string) replaces the
        # earlier entry's target and reward in the earlier entry's place.
        findings: list[Finding] = []
        slots: dict[tuple[int, str], int] = {}
        effective: list[_Written] = []
        for w in written:
            key = (w.source, w.guard_text)
            if w.source not in terminal and key in slots:
                i = slots[key]
                first = effective[i]
                findings.append(
                    Finding(
                        "duplicate-guard",
                        "warning",
                        f"state {w.source}: guard '{w.guard_text}' also on line {first.span.line}; as in the original "
                        f"code, this line's target {w.target} and reward replace that edge's (in its place)",
                        w.span,
                    )
                )
                effective[i] = w
                continue
            if w.source not in terminal:
                slots[key] = len(effective)
            effective.append(w)

        if initial in terminal:
            raise self.error(
                parsed.initial.span,
                f"the initial state {initial} is listed as terminal",
                hint="the original code fails on such a file (KeyError on the first step)",
            )
        has_edges = {w.source for w in effective if w.source not in terminal}
        references: list[tuple[int, Span]] = [(initial, parsed.initial.span)]
        references += [(w.target, w.target_span) for w in effective if w.source not in terminal]
        for u, where in references:
            if u not in terminal and u not in has_edges:
                raise self.error(
                    where,
                    f"state {u} is not terminal and has no outgoing edges",
                    hint=f"list it as terminal ([{u}]) or give it edges; the original code fails "
                    "(KeyError) when it reaches such a state",
                )

        ids = {initial} | terminal | {w.source for w in written} | {w.target for w in written}
        raw = RawMachine(
            states=tuple(str(u) for u in sorted(ids)),
            initial=str(initial),
            terminal=frozenset(str(u) for u in terminal),
            edges=tuple(RawEdge(str(w.source), str(w.target), w.guard, w.reward, w.span) for w in effective),
            propositions=tuple(sorted(self.letters)),
            name=Path(self.filename).stem if self.filename else None,
        )
        return raw, findings


def _read(text: str, filename: str | None) -> tuple[RawMachine, list[Finding]]:
    return _Reader(parse_legacy_file(text, filename)).read()


def parse_legacy(text: str, filename: str | None = None) -> RawMachine:
    """Reads a legacy reward-machine file into a :class:`RawMachine`.

    States are named by their integer ids (``"0"``, ``"1"``, ...), in numeric
    order; the propositions are the letters the guards use, sorted. Edges keep
    the original's priority order (a repeated guard string of a state replaces
    the earlier edge in place) and their source positions.

    Raises:
        SourceError: Bad syntax, an unknown reward function, a malformed guard,
            a state id that is not a non-negative integer, or a state the
            original code would fail on (non-terminal without edges).
    """
    return _read(text, filename)[0]


def load_legacy(path: str | Path) -> RewardMachine:
    """Loads a legacy file as a machine with the original's semantics.

    First matching edge wins; valuations without an edge go to a terminal
    ``fall-off`` state with reward 0.
    """
    return to_machine(parse_legacy(read_source(path), str(path)), legacy_semantics=True)


def _python_lines(text: str) -> list[str]:
    # What `for l in open(file)` yields (universal newlines), without the breaks.
    lines = re.split(r"\r\n|\r|\n", text)
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def lint_legacy(path: str | Path) -> list[Finding]:
    """Checks a legacy file: overlapping guards, fall-off, unreachable states, ...

    Overlaps and gaps are warnings here, since the original code resolves them
    (first matching edge wins; no edge means falling off with reward 0).
    """
    text = read_source(path)
    raw, extra = _read(text, str(path))
    findings: list[Finding] = []
    for f in lint(raw):
        if f.code == "nondeterministic":
            f = Finding(f.code, "warning", f.message + "; the original code takes the earlier edge", f.span)
        elif f.code == "incomplete":
            f = Finding(
                f.code,
                "warning",
                f.message + "; such valuations fall off: the original code ends the episode with reward 0",
                f.span,
            )
        findings.append(f)
    findings.extend(extra)
    for i, line in enumerate(_python_lines(text), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            findings.append(
                Finding(
                    "legacy-incompatible",
                    "warning",
                    f"line {i} is blank or only a comment: the original code evals every line and fails on it",
                    Span(i, 1),
                )
            )
    return findings


# ---------------------------------------------------------------- writing
def _number(x: float) -> str:
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _describe_edge(m: RewardMachine, e: Edge) -> str:
    return (
        f"edge {m.state_label(e.source)} -> {m.state_label(e.target)} "
        f"[{e.guard.to_formula(m.domain, order=m.propositions)}]"
    )


def _reward_call(m: RewardMachine, e: Edge) -> str:
    r = e.reward
    if not r.terms:
        if not math.isfinite(r.constant):
            raise RmdslError(f"{_describe_edge(m, e)}: reward {r.constant} is not a finite number")
        return f"{_CONSTANT}({_number(r.constant)})"
    for name, reward in LEGACY_REWARDS.items():
        if r == reward:
            return f"{name}()"
    raise RmdslError(
        f"{_describe_edge(m, e)}: reward {r} has no counterpart in the legacy format "
        f"(it has {_SUPPORTED}, i.e. c, reward_ctrl, reward_forward + reward_ctrl, -reward_forward + reward_ctrl)"
    )


def _implicit_fall_off(m: RewardMachine) -> int | None:
    """The state to leave implicit: a terminal ``fall-off`` state entered with reward 0."""
    if m.state_names is None:
        return None
    for u, name in enumerate(m.state_names):
        if name == FALL_OFF_STATE and u in m.terminal and u != m.initial:
            if all(e.reward == Reward() for e in m.edges if e.target == u):
                return u
    return None


def _dnf(cubes: list[dict[str, bool]], order: tuple[str, ...]) -> str:
    if any(not c for c in cubes):
        return "True"
    rank = {p: i for i, p in enumerate(order)}

    def key(c: dict[str, bool]) -> list[tuple[int, bool]]:
        return [(rank[p], not c[p]) for p in sorted(c, key=rank.__getitem__)]

    return "|".join(
        "&".join(("" if c[p] else "!") + p for p in sorted(c, key=rank.__getitem__)) for c in sorted(cubes, key=key)
    )


def legacy_letters(propositions: tuple[str, ...]) -> dict[str, str]:
    """A renaming of ``propositions`` to single letters, for :func:`to_legacy`; empty when they are letters already.

    Letters already used keep their name; every other proposition gets the
    first unused letter (``a``-``z``, then ``A``-``Z``), in proposition order.

    Raises:
        RmdslError: More than 52 propositions (the format has no more names).
    """
    def letter(p: str) -> bool:
        return len(p) == 1 and p.isascii() and p.isalpha()

    if all(letter(p) for p in propositions):
        return {}
    free = [c for c in "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ" if c not in propositions]
    others = [p for p in propositions if not letter(p)]
    if len(others) > len(free):
        raise RmdslError(f"{len(propositions)} propositions cannot be written in the legacy format (52 letters at most)")
    return dict(zip(others, free))


def to_legacy(machine: RewardMachine) -> str:
    """The machine in the original code's text format.

    States are numbered by their index in ``machine``. Guards are written as
    DNF strings (the guards' covers; valuations outside the machine's domain
    are don't-cares). A terminal state named ``fall-off`` that is entered with
    reward 0 is left implicit: its edges are omitted, so the original code (and
    :func:`load_legacy`) falls off there by itself.

    Raises:
        RmdslError: A proposition is not a single letter, a reward is not one
            of the original's reward functions (the message names the edge),
            or the initial state is terminal.
    """
    m = machine
    bad = [p for p in m.propositions if not (len(p) == 1 and p.isascii() and p.isalpha())]
    if bad:
        raise RmdslError(
            f"propositions {bad} cannot be written in the legacy format: the original code only "
            "supports single-letter propositions"
        )
    if m.initial in m.terminal:
        raise RmdslError(
            f"the initial state {m.state_label(m.initial)} is terminal; the original code cannot run such a machine"
        )
    sink = _implicit_fall_off(m)
    terminal = sorted(u for u in m.terminal if u != sink)
    lines = [f"{m.initial} # initial state", "[" + ",".join(map(str, terminal)) + "] # terminal state"]
    for u in m.states:
        if u in m.terminal:
            continue
        written = 0
        for e in m.out_edges(u):
            if e.target == sink:
                continue
            cubes = e.guard.cover(m.domain, m.propositions)
            if not cubes:  # never taken on the domain
                continue
            lines.append(f"({e.source},{e.target},'{_dnf(cubes, m.propositions)}',{_reward_call(m, e)})")
            written += 1
        if not written:
            # Every valuation falls off. A never-taken edge keeps the state
            # known to the original code (which fails on states without edges).
            lines.append(f"({u},{u},'False',{_CONSTANT}(0)) # every valuation falls off")
    return "\n".join(lines) + "\n"
