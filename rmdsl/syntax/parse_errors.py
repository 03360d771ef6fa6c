"""lark parse failures as located, readable :class:`~rmdsl.errors.SourceError` objects.

One owner for every grammar of the syntax layer: the task language
(:mod:`rmdsl.syntax.parser`) and the legacy machine files
(:mod:`rmdsl.syntax.legacy_parser`) both build their errors with
:func:`syntax_error`, each passing its own readable names for terminals.
"""

from __future__ import annotations

from collections.abc import Callable

from lark import Lark, UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from rmdsl.errors import SourceError, Span

__all__ = ["accepted_terminals", "describe_expected", "syntax_error"]


def describe_expected(
    parser: Lark, expected: set[str], friendly: dict[str, str] | None = None, keywords: set[str] | None = None
) -> str:
    """Readable list of the terminals a parser state accepts.

    Args:
        parser: The lark parser (to look up the literal text of terminals).
        expected: Terminal names.
        friendly: Terminal name -> description for pattern terminals.
        keywords: Statement keywords to summarise as "a statement" when many.
    """
    friendly = {} if friendly is None else friendly
    words: set[str] = set()
    for name in expected:
        if name in friendly:
            words.add(friendly[name])
            continue
        try:
            pattern = parser.get_terminal(name).pattern
        except KeyError:
            words.add(name.lower())
            continue
        words.add(f"'{pattern.value}'" if pattern.type == "str" else name.lower())
    if keywords:
        found = {w for w in words if w.strip("'") in keywords}
        if len(found) > 3:
            words -= found
            words.add("a statement (task, env, point, prop, spec, reward, machine, ...)")
    ordered = sorted(words)
    if len(ordered) > 12:
        ordered = ordered[:12] + ["..."]
    return ", ".join(ordered)


def accepted_terminals(exc: UnexpectedInput) -> set[str]:
    """The terminals the failing parser state accepts."""
    # The interactive parser knows exactly which terminals the state accepts;
    # lark's own `expected` can be a superset after state merging.
    parser = getattr(exc, "interactive_parser", None)
    if parser is not None:
        try:
            return set(parser.accepts())
        except Exception:  # pragma: no cover - fall back to lark's own list
            pass
    return set(getattr(exc, "expected", None) or getattr(exc, "allowed", None) or ())


def syntax_error(
    exc: UnexpectedInput,
    text: str,
    filename: str | None,
    describe: Callable[[set[str]], str],
    *,
    newline: str | None = None,
    quotes: str = "",
) -> SourceError:
    """The located :class:`SourceError` for a failed lark parse of ``text``.

    One builder for every grammar of the syntax layer (task files here, legacy
    machine files in :mod:`rmdsl.syntax.legacy_parser`): "unexpected
    character", "unexpected name/number/string/token" or "unexpected end of
    input", at the failing position, with a hint listing what the parser
    state accepts.

    Args:
        exc: lark's error.
        text: The text that was parsed.
        filename: Where it came from (for the message).
        describe: Terminal names -> readable list (e.g. a partial
            :func:`describe_expected`).
        newline: The grammar's line-break terminal, if it has one: a break
            where something else was due is "unexpected end of line".
        quotes: Characters that open strings: an unexpected one is reported
            as an unterminated or malformed string.
    """
    expected = accepted_terminals(exc)
    hint = f"expected {describe(expected)}" if expected else None
    if isinstance(exc, UnexpectedCharacters):
        ch = text[exc.pos_in_stream] if 0 <= exc.pos_in_stream < len(text) else "?"
        what = "unterminated or malformed string" if ch in quotes else f"unexpected character {ch!r}"
        return SourceError(what, text=text, filename=filename, span=Span(exc.line, exc.column), hint=hint)
    if isinstance(exc, UnexpectedToken) and exc.token.type != "$END":
        tok = exc.token
        if newline is not None and tok.type == newline:
            what, span = "unexpected end of line", Span(tok.line, tok.column)
        else:
            kind = {"NAME": "name", "NUMBER": "number", "STRING": "string"}.get(tok.type, "token")
            what = f"unexpected {kind} {str(tok)!r}"
            span = Span(tok.line, tok.column, tok.end_line, tok.end_column)
        return SourceError(what, text=text, filename=filename, span=span, hint=hint)
    expected.discard("$END")
    lines = text.splitlines() or [""]
    return SourceError(
        "unexpected end of input",
        text=text,
        filename=filename,
        span=Span(len(lines), len(lines[-1]) + 1),
        hint=f"expected {describe(expected)}" if expected else None,
    )
