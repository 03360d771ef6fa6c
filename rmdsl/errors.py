"""Error types shared by every layer of rmdsl, and the hint of a misspelt name.

Errors about user input carry enough context to point at the culprit: a
:class:`SourceError` knows the file, line and column and renders the offending
line with a caret, so the CLI can print it instead of a traceback; an unknown
name is answered with the closest known one (:func:`did_you_mean`).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass


class RmdslError(Exception):
    """Base class of every error rmdsl raises on purpose."""


@dataclass(frozen=True)
class Span:
    """A region of a source text (1-based line and column, end exclusive)."""

    line: int
    column: int
    end_line: int | None = None
    end_column: int | None = None


class SourceError(RmdslError):
    """A problem located in a source text (task file, formula, legacy file).

    Args:
        message: What is wrong, in one line.
        text: The whole source text, used to show the offending line.
        filename: Shown as the first part of ``file:line:col``.
        span: Where the problem is; ``None`` when it concerns the whole file.
        hint: An optional second line, e.g. what was expected.
    """

    def __init__(
        self,
        message: str,
        *,
        text: str | None = None,
        filename: str | None = None,
        span: Span | None = None,
        hint: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.text = text
        self.filename = filename
        self.span = span
        self.hint = hint

    def with_source(self, text: str | None, filename: str | None) -> "SourceError":
        """Returns a copy that knows the source, keeping what it knew already."""
        return SourceError(
            self.message,
            text=self.text if self.text is not None else text,
            filename=self.filename if self.filename is not None else filename,
            span=self.span,
            hint=self.hint,
        )

    @property
    def location(self) -> str:
        """``file:line:col`` (parts that are unknown are left out)."""
        parts = [self.filename or "<input>"]
        if self.span is not None:
            parts += [str(self.span.line), str(self.span.column)]
        return ":".join(parts)

    def render(self) -> str:
        """The full message: location, the source line with a caret, the hint."""
        lines = [f"{self.location}: error: {self.message}"]
        if self.span is not None and self.text is not None:
            source_lines = self.text.split("\n")  # lark counts lines by \n only
            if 1 <= self.span.line <= len(source_lines):
                src = source_lines[self.span.line - 1].expandtabs(1)
                if len(src) > 200:  # keep a caret readable on minified input
                    start = max(0, self.span.column - 100)
                    src = src[start : start + 200]
                    col = self.span.column - start
                else:
                    col = self.span.column
                width = 1
                if self.span.end_line == self.span.line and self.span.end_column:
                    width = max(1, self.span.end_column - self.span.column)
                width = min(width, max(1, len(src) - col + 1))
                lines.append(f"    {src}")
                lines.append("    " + " " * (col - 1) + "^" * width)
        if self.hint:
            lines.append(f"  hint: {self.hint}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.render()


class MachineError(RmdslError):
    """A reward machine that violates an invariant (nondeterminism, gaps)."""


class InputLimitError(RmdslError):
    """Input too large or too complex to process safely."""


class OutputError(RmdslError):
    """An output path that cannot or must not be written (the message names it).

    Raised for targets that writing would destroy (a folder, a block device)
    and for failed writes (a full disk, a FIFO nobody reads, a missing
    permission), so a command never reports success having written nothing.
    """


def did_you_mean(name: str, candidates: Iterable[str], lead: str = "") -> str:
    """The hint ``"did you mean 'x'?"`` naming the candidate closest to ``name``, or ``""``.

    Closeness is :func:`difflib.get_close_matches`' (ratio at least 0.6), so a
    name like none of the candidates gets no hint rather than a wild guess.

    Args:
        name: The unknown name the user wrote.
        candidates: The known names.
        lead: Put before a non-empty hint (e.g. ``"; "`` to append it to a
            message), so a message without a hint keeps no stray separator.
    """
    close = difflib.get_close_matches(name, list(candidates), n=1)
    return f"{lead}did you mean {close[0]!r}?" if close else ""
