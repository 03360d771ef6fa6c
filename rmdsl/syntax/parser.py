"""Parsing of task files, domain files, formulas and guards (lark, LALR) into the AST.

Parse errors become :class:`~rmdsl.errors.SourceError` with the position and
a readable list of what was expected. Input that is too large, not text, or
nested too deeply is refused with a clear message rather than a traceback or
a hang:

* files are read with a bounded read (at most :data:`MAX_SOURCE_BYTES` + 1
  bytes, whatever the file claims its size is), and only regular files are
  read: FIFOs, pipes, sockets and devices are refused before any read, so
  ``/dev/zero`` cannot fill memory and a FIFO nobody writes to cannot hang;
* a UTF-8 byte-order mark at the start of the text is dropped;
* number literals must be finite doubles (``1e309`` is an error at the
  literal), integer env arguments must fit in 64 bits.

Size: about 530 lines, one module on purpose: the grammar's three entry
points (task files, formulas, guards) share the tree-to-AST transformer and
the hints of their error messages.
"""

from __future__ import annotations

import codecs
import functools
import math
from pathlib import Path

from lark import Lark, Token, Tree, UnexpectedInput
from lark.visitors import Transformer_NonRecursive, VisitError, v_args

from rmdsl.errors import InputLimitError, SourceError, Span
from rmdsl.fileio import NotRegularFileError, read_bounded
from rmdsl.resources import data_path
from rmdsl.syntax import ast
from rmdsl.syntax.parse_errors import describe_expected, syntax_error

#: Largest task file accepted (bytes); real task files are a few KiB.
MAX_SOURCE_BYTES = 1 << 20
#: Deepest nesting of formulas and expressions accepted.
MAX_DEPTH = 200
#: Largest magnitude of an integer env argument (it may reach C code as int64).
MAX_ENV_INT = 2**63 - 1
#: Words a proposition cannot be named: the formula language's operators and
#: constants, and ``else`` of machine edges. After ``prop`` the contextual
#: lexer reads them as names, but in a formula they are operators again.
RESERVED_NAMES = frozenset({"then", "either", "forever", "true", "false", "X", "WX", "F", "G", "U", "R", "else"})


class _LiteralError(Exception):
    """A bad literal found while building the AST (located; the text is added later)."""

    def __init__(self, message: str, token: Token, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.span = _span_of(token)
        self.hint = hint


def _float(token: Token) -> float:
    """The value of a NUMBER token, refusing literals beyond the double range."""
    value = float(token)
    if not math.isfinite(value):
        shown = str(token) if len(token) <= 24 else f"{str(token)[:20]}... ({len(token)} characters)"
        raise _LiteralError(
            f"number {shown} is too large: numbers must be finite (at most about 1.8e308)", token
        )
    return value


def grammar_path(name: str = "rmdsl.lark") -> Path:
    """Locates a grammar file: inside the installed package, else the repo's ``grammar/``."""
    return data_path("grammar", name)


@functools.cache
def _lark(start: str = "task_file") -> Lark:
    # One parser per start symbol: shared LALR states would otherwise make
    # "expected ..." hints mention tokens of the other entry points.
    return Lark(
        grammar_path().read_text(encoding="utf-8"),
        parser="lalr",
        start=start,
        propagate_positions=True,
        maybe_placeholders=True,
    )


def _span_of(meta_or_token: object) -> Span | None:
    line = getattr(meta_or_token, "line", None)
    if line is None:
        return None
    return Span(
        line,
        getattr(meta_or_token, "column", 1),
        getattr(meta_or_token, "end_line", None),
        getattr(meta_or_token, "end_column", None),
    )


def _string_literal(token: Token) -> str:
    body = token[1:-1]
    out: list[str] = []
    i = 0
    escapes = {"n": "\n", "t": "\t", '"': '"', "\\": "\\"}
    while i < len(body):
        ch = body[i]
        if ch == "\\" and i + 1 < len(body):
            out.append(escapes.get(body[i + 1], body[i + 1]))
            i += 2
        else:
            out.append(ch)
            i += 1
    return "".join(out)


@v_args(meta=True)
class _ToAst(Transformer_NonRecursive):
    """Turns the lark parse tree into :mod:`rmdsl.syntax.ast` nodes.

    Each rule method receives the tree's ``meta`` (its position, empty for a
    rule that matched no text) and its transformed children; rules without a
    method stay lark trees.
    """

    # ---- formulas
    def formula(self, meta, c):
        return c[0]

    guard_only = formula

    def f_true(self, meta, c):
        return ast.Const(True, span=_span_of(meta))

    def f_false(self, meta, c):
        return ast.Const(False, span=_span_of(meta))

    def f_prop(self, meta, c):
        return ast.Prop(str(c[0]), span=_span_of(c[0]))

    def f_not(self, meta, c):
        return ast.Not(c[0], span=_span_of(meta))

    def f_next(self, meta, c):
        return ast.Next(c[0], span=_span_of(meta))

    def f_weak_next(self, meta, c):
        return ast.WeakNext(c[0], span=_span_of(meta))

    def f_eventually(self, meta, c):
        return ast.Eventually(c[0], span=_span_of(meta))

    def f_always(self, meta, c):
        return ast.Always(c[0], span=_span_of(meta))

    def f_and(self, meta, c):
        return ast.And(c[0], c[1], span=_span_of(meta))

    def f_or(self, meta, c):
        return ast.Or(c[0], c[1], span=_span_of(meta))

    def f_implies(self, meta, c):
        return ast.Implies(c[0], c[1], span=_span_of(meta))

    def f_iff(self, meta, c):
        return ast.Iff(c[0], c[1], span=_span_of(meta))

    def f_until(self, meta, c):
        return ast.Until(c[0], c[1], span=_span_of(meta))

    def f_release(self, meta, c):
        return ast.Release(c[0], c[1], span=_span_of(meta))

    def f_seq(self, meta, c):
        # Sequencing is associative, so nested chains flatten into one node
        # (this also makes print -> parse an exact round trip).
        steps: tuple[ast.Formula, ...] = ()
        for part in c:
            steps += part.steps if isinstance(part, ast.Then) else (part,)
        return ast.Then(steps, span=_span_of(meta))

    def f_either(self, meta, c):
        return ast.Either(tuple(c), span=_span_of(meta))

    def f_forever(self, meta, c):
        return ast.Forever(c[0], span=_span_of(meta))

    # ---- expressions
    def e_number(self, meta, c):
        return ast.Number(_float(c[0]), span=_span_of(c[0]))

    def e_true(self, meta, c):
        return ast.BoolLit(True, span=_span_of(meta))

    def e_false(self, meta, c):
        return ast.BoolLit(False, span=_span_of(meta))

    def e_name(self, meta, c):
        return ast.Name(str(c[0]), span=_span_of(c[0]))

    def e_call(self, meta, c):
        args = tuple(a for a in c[1:] if a is not None)
        return ast.Call(str(c[0]), args, span=_span_of(meta))

    def e_tuple(self, meta, c):
        return ast.TupleExpr(tuple(c), span=_span_of(meta))

    def e_minus(self, meta, c):
        return ast.Unary("-", c[0], span=_span_of(meta))

    def e_neg(self, meta, c):
        return ast.Unary("!", c[0], span=_span_of(meta))

    def _binary(op):  # noqa: N805 - a small factory used in the class body
        def rule(self, meta, c):
            return ast.Binary(op, c[0], c[1], span=_span_of(meta))

        return rule

    e_add = _binary("+")
    e_sub = _binary("-")
    e_mul = _binary("*")
    e_div = _binary("/")
    e_and = _binary("&")
    e_or = _binary("|")

    def e_compare(self, meta, c):
        operands = tuple(c[0::2])
        ops = tuple(str(t) for t in c[1::2])
        return ast.Compare(operands, ops, span=_span_of(meta))

    # ---- rewards
    def reward_constant(self, meta, c):
        return (_float(c[0]), ())

    def reward_named(self, meta, c):
        return (0.0, ((str(c[0]), 1.0, _span_of(c[0])),))

    def reward_scaled(self, meta, c):
        return (0.0, ((str(c[1]), _float(c[0]), _span_of(c[1])),))

    def reward_negated(self, meta, c):
        const, terms = c[0]
        return (-const, tuple((n, -k, s) for n, k, s in terms))

    def reward_plus(self, meta, c):
        return c[0]

    reward_minus = reward_negated

    def reward_expr(self, meta, c):
        const = 0.0
        terms: list[tuple[str, float, Span | None]] = []
        for k, ts in c:
            const += k
            terms.extend(ts)
        return ast.RewardExpr(const, tuple(terms), span=_span_of(meta))

    # ---- statements
    def task_file(self, meta, c):
        return tuple(c)

    def task_stmt(self, meta, c):
        return ast.TaskStmt(str(c[0]), _string_literal(c[1]) if c[1] is not None else None, span=_span_of(meta))

    def description_stmt(self, meta, c):
        return ast.DescriptionStmt(_string_literal(c[0]), span=_span_of(meta))

    def env_stmt(self, meta, c):
        args = tuple(a for a in c[1:] if a is not None)
        return ast.EnvStmt(_string_literal(c[0]), args, span=_span_of(meta))

    def env_arg(self, meta, c):
        return ast.EnvArg(str(c[0]), c[1], span=_span_of(meta))

    def number_value(self, meta, c):
        text = str(c[0])
        if not text.isdigit():
            return _float(c[0])
        value = int(text)
        if value > MAX_ENV_INT:
            raise _LiteralError(
                f"integer {text if len(text) <= 24 else text[:20] + '...'} is too large for an env argument",
                c[0],
                f"integers must be at most 2**63 - 1 = {MAX_ENV_INT}",
            )
        return value

    def negative_number_value(self, meta, c):
        return -self.number_value(meta, c)

    def string_value(self, meta, c):
        return _string_literal(c[0])

    def true_value(self, meta, c):
        return True

    def false_value(self, meta, c):
        return False

    def none_value(self, meta, c):
        return None

    def list_value(self, meta, c):
        return [v for v in c if v is not None] if c != [None] else []

    def max_steps_stmt(self, meta, c):
        return ast.MaxStepsStmt(float(c[0]), span=_span_of(meta))  # the compiler checks the range

    def start_dist(self, meta, c):
        args = tuple(a for a in c[2:] if a is not None)
        return ast.StartStmt(str(c[0]), str(c[1]), args, span=_span_of(meta))

    def start_fixed(self, meta, c):
        return ast.StartStmt(str(c[0]), "fixed", (c[1],), span=_span_of(meta))

    def point_stmt(self, meta, c):
        return ast.PointStmt(str(c[0]), c[1], span=_span_of(c[0]))

    def prop_stmt(self, meta, c):
        return ast.PropStmt(str(c[0]), c[1], span=_span_of(c[0]))

    def exclusive_stmt(self, meta, c):
        return ast.ExclusiveStmt(tuple((str(t), _span_of(t)) for t in c), span=_span_of(meta))

    def assume_stmt(self, meta, c):
        return ast.AssumeStmt(c[0], span=_span_of(meta))

    def spec_stmt(self, meta, c):
        return ast.SpecStmt(c[0], span=_span_of(meta))

    def reward_stmt(self, meta, c):
        return ast.RewardStmt(str(c[0]), c[1], span=_span_of(meta))

    def machine_stmt(self, meta, c):
        return ast.MachineStmt(tuple(c), span=_span_of(meta))

    def machine_initial(self, meta, c):
        return ast.MachineInitial(str(c[0]), span=_span_of(meta))

    def machine_terminal(self, meta, c):
        return ast.MachineTerminal(tuple(str(t) for t in c), span=_span_of(meta))

    def machine_edge(self, meta, c):
        return ast.MachineEdge(str(c[0]), str(c[1]), c[2], c[3], span=_span_of(meta))

    def else_guard(self, meta, c):
        return None

    # ---- declared quantities and domain files
    def quantity_stmt(self, meta, c):
        return ast.QuantityStmt(str(c[0]), tuple(c[1:]), span=_span_of(c[0]))

    def source(self, meta, c):
        kind, (key, quoted), field = c
        return ast.SourceExpr(str(kind), key, quoted, None if field is None else str(field), span=_span_of(meta))

    def source_string(self, meta, c):
        return (_string_literal(c[0]), True)

    def source_number(self, meta, c):
        return (str(c[0]), False)

    def position_stmt(self, meta, c):
        return ast.PositionStmt(tuple((str(t), _span_of(t)) for t in c), span=_span_of(meta))

    def term_stmt(self, meta, c):
        return ast.TermStmt(tuple((str(t), _span_of(t)) for t in c), cost=False, span=_span_of(meta))

    def cost_stmt(self, meta, c):
        return ast.TermStmt(tuple((str(t), _span_of(t)) for t in c), cost=True, span=_span_of(meta))

    def domain_file(self, meta, c):
        return tuple(c)

    def domain_stmt(self, meta, c):
        ids = tuple(_string_literal(t) for t in c if isinstance(t, Token) and t.type == "STRING")
        args = tuple(a for a in c if isinstance(a, ast.EnvArg))
        return ast.DomainStmt(ids, args, span=_span_of(meta))


_FRIENDLY_TERMINALS = {
    "NAME": "a name",
    "NUMBER": "a number",
    "STRING": 'a "string"',
    "CMP_OP": "a comparison (<, <=, >, >=, ==, !=)",
    "REWARD_KIND": "complete, cycle, step, fail or env_end",
    "$END": "end of input",
}
_STATEMENT_KEYWORDS = {
    "task", "description", "env", "max_steps", "start", "point", "prop",
    "exclusive", "assume", "spec", "reward", "machine", "quantity", "position",
    "term", "cost", "domain",
}


def _describe_expected(expected: set[str]) -> str:
    return describe_expected(_lark(), expected, _FRIENDLY_TERMINALS, _STATEMENT_KEYWORDS)


def _check_depth(tree: Tree, text: str, filename: str | None) -> None:
    stack = [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            meta = node.meta
            span = Span(meta.line, meta.column) if not meta.empty else None
            raise SourceError(
                f"expression nested more than {MAX_DEPTH} levels deep",
                text=text,
                filename=filename,
                span=span,
                hint="split it into named propositions or simpler formulas",
            )
        stack.extend((ch, depth + 1) for ch in node.children if isinstance(ch, Tree))


def _strip_bom(text: str) -> str:
    # Editors on Windows like to start UTF-8 files with a byte-order mark; it
    # carries no meaning in UTF-8, so it is dropped rather than refused.
    return text[1:] if text.startswith("\ufeff") else text


def _reserved_definition(text: str, filename: str | None, end: int) -> SourceError | None:
    """A ``prop`` statement before offset ``end`` that defines a reserved word, as an error.

    A proposition named ``F`` parses at its definition but makes every formula
    that uses it a syntax error further down; the definition is the mistake to
    report, so a failed parse looks for one first.
    """
    tokens = _lark().lex(text)
    window: list[Token] = []
    try:
        for tok in tokens:
            if tok.start_pos is not None and tok.start_pos >= end:
                break
            window = (window + [tok])[-3:]
            if (
                len(window) == 3
                and window[0].type == "PROP"
                and window[1].type != "NAME"
                and str(window[1]) in RESERVED_NAMES
                and window[2].type == "EQUAL"
            ):
                return reserved_name_error(str(window[1]), _span_of(window[1]), text, filename)
    except UnexpectedInput:  # the text cannot even be lexed this far: report the parse error
        return None
    return None


def reserved_name_error(name: str, span: Span | None, text: str | None, filename: str | None) -> SourceError:
    """The located error for a keyword or operator (``RESERVED_NAMES``) used as a proposition name."""
    what = "an operator" if name in {"X", "WX", "F", "G", "U", "R", "then"} else "a keyword"
    return SourceError(
        f"{name!r} is {what} of the task language and cannot name a proposition",
        text=text,
        filename=filename,
        span=span,
        hint="choose another name, e.g. in lowercase",
    )


def _parse(text: str, start: str, filename: str | None):
    if len(text) > MAX_SOURCE_BYTES:
        raise InputLimitError(
            f"{filename or '<input>'}: input is {len(text) / 1e6:.1f} MB; "
            f"the limit is {MAX_SOURCE_BYTES // 1024} KiB"
        )
    if "\x00" in text:
        raise SourceError("input contains NUL bytes: this is not a text file", filename=filename)
    try:
        tree = _lark(start).parse(text)
    except UnexpectedInput as exc:
        error = syntax_error(exc, text, filename, _describe_expected)
        if start == "task_file":
            pos = getattr(exc, "pos_in_stream", None)
            token = getattr(exc, "token", None)
            if token is not None and getattr(token, "start_pos", None) is not None:
                pos = token.start_pos
            error = _reserved_definition(text, filename, len(text) if pos is None else pos) or error
        raise error from None
    _check_depth(tree, text, filename)
    try:
        return _ToAst().transform(tree)
    except VisitError as exc:
        # lark wraps whatever a rule method raises; only a bad literal is the
        # user's mistake, anything else is a bug and surfaces as itself.
        error = exc.orig_exc
        if isinstance(error, _LiteralError):
            raise SourceError(error.message, text=text, filename=filename, span=error.span, hint=error.hint) from None
        raise error from None


def decode_source(data: bytes, filename: str | None = None) -> str:
    """Decodes the bytes of a source file, refusing binary or oversized input.

    A UTF-8 byte-order mark at the start is dropped.
    """
    if len(data) > MAX_SOURCE_BYTES:
        raise InputLimitError(
            f"{filename or '<input>'}: file is larger than {MAX_SOURCE_BYTES // 1024} KiB, "
            f"the limit for task files"
        )
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    if b"\x00" in data:
        raise SourceError("file contains NUL bytes: this is not a text file", filename=filename)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise SourceError(
            f"file is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})",
            filename=filename,
            span=Span(line, col),
        ) from None


def read_source(path: str | Path) -> str:
    """Reads a source file as text, with the checks of :func:`decode_source`.

    Only regular files are read (symlinks are followed). Anything else is
    refused before reading: a FIFO or pipe could block forever waiting for a
    writer, a device such as ``/dev/zero`` never ends. The read is bounded: at
    most one byte more than :data:`MAX_SOURCE_BYTES` is read, whatever size the
    file reports (files in ``/proc`` report 0, files may grow meanwhile).

    Raises:
        SourceError: The file cannot be opened, is not a regular file, or is
            not UTF-8 text.
        InputLimitError: The file is larger than :data:`MAX_SOURCE_BYTES`.
    """
    name = str(path)
    try:
        data, size = read_bounded(name, MAX_SOURCE_BYTES)
    except NotRegularFileError as exc:
        hint = None if exc.what == "a directory" else "task files must be regular files; save the text to a file first"
        raise SourceError(f"is {exc.what}, not a task file", filename=name, hint=hint) from None
    except OSError as exc:
        raise SourceError(f"cannot read file: {exc.strerror}", filename=name) from None
    if size > MAX_SOURCE_BYTES:
        raise InputLimitError(f"{name}: file is {size / 1e6:.1f} MB; the limit for task files is {MAX_SOURCE_BYTES // 1024} KiB")
    return decode_source(data, name)


def parse_task_file(text: str, filename: str | None = None) -> ast.TaskFile:
    """Parses the text of a task file."""
    text = _strip_bom(text)
    statements = _parse(text, "task_file", filename)
    return ast.TaskFile(statements, text=text, filename=filename)


def parse_domain_file(text: str, filename: str | None = None) -> ast.TaskFile:
    """Parses the text of a domain file (``domain``, ``quantity``, ``position``, ``term``, ``cost``)."""
    text = _strip_bom(text)
    statements = _parse(text, "domain_file", filename)
    return ast.TaskFile(statements, text=text, filename=filename)


def parse_formula(text: str, filename: str | None = None) -> ast.Formula:
    """Parses a temporal formula (LTLf with the sequencing forms)."""
    return _parse(_strip_bom(text), "formula", filename)


def parse_guard(text: str, filename: str | None = None) -> ast.Formula:
    """Parses a propositional formula (no ``then``/``either``/``forever`` at top level)."""
    return _parse(_strip_bom(text), "guard_only", filename)
