"""Writing reward-machine diagrams to files.

``.dot`` (or ``.gv``) files are the DOT text itself and need nothing else;
``.svg``, ``.png`` and ``.pdf`` are laid out by Graphviz's ``dot`` program,
which the ``graphviz`` package runs (:func:`graphviz.pipe`). This is the only
module that runs Graphviz.

Deliberate deviation: ``graphviz.pipe`` takes no timeout, so a ``dot`` run
is not cut off (the project's own machines lay out in well under a second;
an enormous machine may take long, but it ends).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import graphviz

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_bytes
from rmdsl.render.dot import to_digraph

if TYPE_CHECKING:  # pragma: no cover
    from rmdsl.automaton.machine import RewardMachine

__all__ = ["SUPPORTED_FORMATS", "DOT_NOT_FOUND", "have_dot", "render", "render_bytes"]

#: Output formats :func:`render` writes.
SUPPORTED_FORMATS = ("dot", "svg", "png", "pdf")

_SUFFIX_FORMATS = {".dot": "dot", ".gv": "dot", ".svg": "svg", ".png": "png", ".pdf": "pdf"}

#: The message of the error raised when ``dot`` is needed but missing.
DOT_NOT_FOUND = (
    "Graphviz 'dot' not found: install it (Debian/Ubuntu: apt-get install graphviz; "
    "macOS: brew install graphviz) or render to .dot"
)

_PNG_DPI = 144  # crisp on high-density screens, still small files


def _find_dot() -> str | None:
    """The path of the ``dot`` executable on ``PATH``, or ``None``."""
    return shutil.which("dot")


def have_dot() -> bool:
    """Whether Graphviz's ``dot`` program is available (needed for svg/png/pdf)."""
    return _find_dot() is not None


def _supported() -> str:
    return ", ".join("." + f for f in SUPPORTED_FORMATS) + " (.gv is also read as .dot)"


def _resolve_format(path: Path, format: str | None) -> str:
    if format is not None:
        fmt = format.lower().lstrip(".")
        if fmt == "gv":
            fmt = "dot"
        if fmt not in SUPPORTED_FORMATS:
            raise ValueError(f"unsupported diagram format {format!r}; supported: {_supported()}")
        return fmt
    suffix = path.suffix.lower()
    if suffix not in _SUFFIX_FORMATS:
        shown = repr(suffix) if suffix else "no suffix"
        raise ValueError(
            f"cannot tell the diagram format of {str(path)!r} ({shown}); "
            f"use one of {_supported()} or pass format="
        )
    return _SUFFIX_FORMATS[suffix]


def _run_dot(text: str, fmt: str) -> bytes:
    """Lays out the DOT ``text`` with ``dot -T<fmt>``; its output.

    Raises:
        RmdslError: ``dot`` is missing (:data:`DOT_NOT_FOUND`) or failed.
    """
    if _find_dot() is None:  # checked first: a clear message before any work
        raise RmdslError(DOT_NOT_FOUND)
    try:
        data = graphviz.pipe("dot", fmt, text.encode("utf-8"), quiet=True)
    except graphviz.ExecutableNotFound as exc:  # removed between the check and the run
        raise RmdslError(DOT_NOT_FOUND) from exc
    except PermissionError as exc:
        raise RmdslError(DOT_NOT_FOUND) from exc
    except graphviz.CalledProcessError as exc:
        stderr = exc.stderr or b""
        detail = (stderr.decode("utf-8", "replace") if isinstance(stderr, bytes) else stderr).strip() or "no output"
        raise RmdslError(f"Graphviz 'dot' failed to render {fmt} (exit status {exc.returncode}): {detail}") from exc
    if not data:
        raise RmdslError(f"Graphviz 'dot' failed to render {fmt} (exit status 0): no output")
    return data


def render_bytes(machine: "RewardMachine", format: str, **dot_options: object) -> bytes:
    """The diagram of ``machine`` in ``format`` (``"dot"``, ``"svg"``, ``"png"`` or ``"pdf"``).

    Args:
        machine: The reward machine.
        format: The output format; ``"dot"`` needs nothing, the others need
            Graphviz's ``dot`` program.
        **dot_options: Passed to :func:`rmdsl.render.dot.to_dot`
            (``title``, ``rankdir``, ``show_state_names``).

    Raises:
        ValueError: The format is unknown, or a ``dot_options`` value is invalid.
        RmdslError: ``dot`` is needed but not installed, or it failed.
    """
    fmt = _resolve_format(Path(), format)
    graph = to_digraph(machine, **dot_options)  # type: ignore[arg-type]
    if fmt == "dot":
        return graph.source.encode("utf-8")
    if fmt == "png":
        # What `dot -Gdpi=...` would set; graphviz.pipe takes no extra arguments.
        graph.attr("graph", dpi=str(_PNG_DPI))
    return _run_dot(graph.source, fmt)


def render(
    machine: "RewardMachine",
    path: str | os.PathLike[str],
    *,
    format: str | None = None,
    **dot_options: object,
) -> Path:
    """Draws ``machine`` into a file.

    Args:
        machine: The reward machine.
        path: Where to write; its suffix picks the format unless ``format`` is
            given: ``.dot``/``.gv`` (DOT text, needs nothing), ``.svg``,
            ``.png`` or ``.pdf`` (need Graphviz's ``dot`` program).
        format: ``"dot"``, ``"svg"``, ``"png"`` or ``"pdf"``, overriding the
            suffix.
        **dot_options: Passed to :func:`rmdsl.render.dot.to_dot`
            (``title``, ``rankdir``, ``show_state_names``).

    Returns:
        The path written. A regular file is replaced atomically (readers see
        either the old file or the complete new one); a symlink is followed and
        a character device or FIFO written in place (see :mod:`rmdsl.fileio`).

    Raises:
        ValueError: The format is unknown (the message lists the supported
            ones), or a ``dot_options`` value is invalid.
        RmdslError: ``dot`` is needed but not installed, or it failed.
        OutputError: The target must not be written (a folder, a block device) or
            the write failed (e.g. the disk is full).
    """
    path = Path(path).expanduser()
    fmt = _resolve_format(path, format)
    return write_bytes(path, render_bytes(machine, fmt, **dot_options))
