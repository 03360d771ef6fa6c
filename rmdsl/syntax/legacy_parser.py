"""Parsing the text format of the original reward-machine code (no evaluation).

The format (Toro Icarte et al., github.com/RToroIcarte/reward_machines) is
one Python literal per line: the initial state, the list of terminal states,
then one tuple ``(u1, u2, 'dnf', RewardFunction(...))`` per edge. The original
``eval``s each line; this module reads them with a real grammar
(``grammar/legacy.lark``) into plain data, :class:`LegacyFile`, and never
evaluates anything. What the values *mean* (state ids, reward functions, the
original's semantics) is the compiler's business:
:mod:`rmdsl.compiler.legacy` builds the machine from this structure.

Values are kept loose (a number, string, name or call, with its text and
position) so that the compiler can say what is wrong with a state id or
reward instead of a bare syntax error. Guard strings have their own small
grammar (the original ``evaluate_dnf``'s): :func:`parse_legacy_guard` reads
one into a DNF of literals, refusing what the original would silently
mis-evaluate (whitespace, parentheses, multi-letter names).

Parse errors are :class:`~rmdsl.errors.SourceError` objects with file:line:col,
built by :func:`rmdsl.syntax.parse_errors.syntax_error`, the builder the
task language uses too.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

from lark import Lark, Token, Tree, UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from rmdsl.errors import InputLimitError, SourceError, Span
from rmdsl.syntax.parse_errors import accepted_terminals, describe_expected, syntax_error
from rmdsl.syntax.parser import MAX_SOURCE_BYTES, grammar_path

__all__ = [
    "LegacyEdgeLine",
    "LegacyFile",
    "LegacyLiteral",
    "LegacyValue",
    "parse_legacy_file",
    "parse_legacy_guard",
]


@dataclass(frozen=True)
class LegacyValue:
    """One value as written: a number, a quoted string, a name or a call.

    Attributes:
        kind: ``"number"``, ``"string"``, ``"name"`` or ``"call"``.
        text: The literal text (a string keeps its quotes; a call: its name).
        span: Where the whole value is.
        args: A call's arguments (empty for the other kinds).
        name_span: Where a call's name is (``None`` for the other kinds).
    """

    kind: str
    text: str
    span: Span
    args: tuple["LegacyValue", ...] = ()
    name_span: Span | None = None


@dataclass(frozen=True)
class LegacyEdgeLine:
    """One edge line ``(source, target, guard, reward)`` as written."""

    source: LegacyValue
    target: LegacyValue
    guard: LegacyValue
    reward: LegacyValue
    span: Span


@dataclass(frozen=True)
class LegacyFile:
    """A parsed legacy file: what each line holds, in file order."""

    initial: LegacyValue
    terminals: tuple[LegacyValue, ...]
    edges: tuple[LegacyEdgeLine, ...]
    text: str
    filename: str | None = None


@dataclass(frozen=True)
class LegacyLiteral:
    """One literal of a guard: ``atom`` (a letter, ``"True"`` or ``"False"``), maybe negated."""

    atom: str
    negated: bool


@functools.cache
def _lark(start: str) -> Lark:
    # One parser per start symbol, so each has only its own terminals.
    return Lark(
        grammar_path("legacy.lark").read_text(encoding="utf-8"),
        parser="lalr",
        start=start,
        propagate_positions=True,
        maybe_placeholders=False,
    )


_FRIENDLY = {
    "NUMBER": "a number",
    "STRING": "a quoted string",
    "NAME": "a name",
    "_NL": "end of line",
    "$END": "end of input",
    "PROP": "a proposition (one letter)",
}


def _describe(start: str) -> Callable[[set[str]], str]:
    return lambda expected: describe_expected(_lark(start), expected, _FRIENDLY)


def _span(item: Tree | Token) -> Span:
    if isinstance(item, Token):
        return Span(item.line, item.column, item.end_line, item.end_column)
    m = item.meta
    return Span(m.line, m.column, m.end_line, m.end_column)


def _value(node: Tree) -> LegacyValue:
    if node.data == "call":
        name_tok, *args = node.children
        return LegacyValue("call", str(name_tok), _span(node), tuple(_value(a) for a in args), _span(name_tok))
    return LegacyValue(str(node.data), str(node.children[0]), _span(node))


def parse_legacy_file(text: str, filename: str | None = None) -> LegacyFile:
    """Parses the text of a legacy reward-machine file.

    Blank and comment-only lines are accepted (the compiler's lint warns that
    the original would fail on them).

    Raises:
        InputLimitError: The text is larger than
            :data:`~rmdsl.syntax.parser.MAX_SOURCE_BYTES`.
        SourceError: The text contains NUL bytes or is not in the format.
    """
    if len(text) > MAX_SOURCE_BYTES:
        raise InputLimitError(
            f"{filename or '<input>'}: input is {len(text) / 1e6:.1f} MB; the limit is {MAX_SOURCE_BYTES // 1024} KiB"
        )
    if "\x00" in text:
        raise SourceError("input contains NUL bytes: this is not a text file", filename=filename)
    try:
        tree = _lark("legacy_file").parse(text)
    except UnexpectedInput as exc:
        raise syntax_error(exc, text, filename, _describe("legacy_file"), newline="_NL", quotes="'\"") from None
    initial_node, terminals_node, *edge_nodes = tree.children
    edges = []
    for e in edge_nodes:
        src, tgt, guard, reward = (_value(c) for c in e.children)
        edges.append(LegacyEdgeLine(src, tgt, guard, reward, _span(e)))
    return LegacyFile(
        initial=_value(initial_node.children[0]),
        terminals=tuple(_value(v) for v in terminals_node.children),
        edges=tuple(edges),
        text=text,
        filename=filename,
    )


def parse_legacy_guard(
    value: LegacyValue, text: str, filename: str | None = None
) -> tuple[tuple[LegacyLiteral, ...], ...]:
    """Parses a quoted guard string of a legacy file as the original's DNF.

    The original ``evaluate_dnf`` splits on ``|``, then on ``&``, then strips
    leading ``!`` characters; atoms are single letters or ``True``/``False``. There is
    no grouping and no whitespace stripping, so parentheses, whitespace,
    escapes and ``#`` are refused here, located at the character in ``text``.

    Args:
        value: A ``"string"`` value of the file (with its quotes).
        text: The file's text (for error positions).
        filename: The file's name.

    Returns:
        The disjuncts, each a conjunction of literals, as written.

    Raises:
        SourceError: The guard is empty or not in that form.
    """
    body = value.text[1:-1]
    line, col0 = value.span.line, value.span.column + 1  # column of the body's first character

    def at(i: int, width: int = 1) -> Span:
        return Span(line, col0 + i, line, col0 + i + width)

    def error(span: Span, message: str, hint: str | None = None) -> SourceError:
        return SourceError(message, text=text, filename=filename, span=span, hint=hint)

    if not body:
        raise error(value.span, "empty guard", hint="the original code would treat '' as always true; write 'True'")
    for i, ch in enumerate(body):
        if ch == "\\":
            raise error(at(i), "escape sequences are not supported in guards")
        if ch.isspace():
            raise error(
                at(i),
                "whitespace in a guard",
                hint="the original code does not strip it: ' a' is compared literally and never holds",
            )
        if ch == "#":
            raise error(at(i), "unexpected character '#' in guard")
    try:
        tree = _lark("dnf").parse(body)
    except UnexpectedInput as exc:
        raise _guard_error(exc, body, at, error) from None
    cubes = []
    for conj in tree.children:
        literals = []
        for lit in conj.children:
            *nots, atom = lit.children
            name = str(atom.children[0]) if atom.data == "prop" else ("True" if atom.data == "true" else "False")
            literals.append(LegacyLiteral(name, len(nots) % 2 == 1))
        cubes.append(tuple(literals))
    return tuple(cubes)


def _guard_error(
    exc: UnexpectedInput, body: str, at: Callable[..., Span], error: Callable[..., SourceError]
) -> SourceError:
    # Positions are offsets into the guard's body; `at` maps them into the file.
    # The messages name what the original's evaluate_dnf lacks (grouping, long
    # names), which the generic builder cannot know.
    expected = accepted_terminals(exc) - {"$END"}
    hint = f"expected {_describe('dnf')(expected)}" if expected else None
    if isinstance(exc, UnexpectedCharacters):
        i = exc.pos_in_stream
        ch = body[i] if 0 <= i < len(body) else "?"
        if ch in "()":
            return error(
                at(i),
                "parentheses are not supported in guards",
                hint="the original evaluate_dnf has no grouping; write the guard in DNF, e.g. 'a&b|a&c'",
            )
        return error(at(i), f"unexpected character {ch!r} in guard", hint=hint)
    if isinstance(exc, UnexpectedToken) and exc.token.type != "$END":
        tok = exc.token
        i = tok.start_pos
        if tok.type in ("PROP", "TRUE", "FALSE") and i > 0 and body[i - 1].isalpha():
            return error(
                at(i),
                f"unexpected {str(tok)!r} in guard: propositions are single letters",
                hint="join literals with & or |; the original tests each letter with `in` on a string of events",
            )
        return error(at(i, len(tok)), f"unexpected {str(tok)!r} in guard", hint=hint)
    return error(at(len(body)), "the guard ends too early", hint=hint)
