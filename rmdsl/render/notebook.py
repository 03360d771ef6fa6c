"""Reward machines in Jupyter notebooks: shown as their diagram.

The automaton layer owns the rich-display method
(:meth:`rmdsl.automaton.machine.RewardMachine._repr_svg_`, which compiled
tasks delegate to) but cannot draw; this module fills its hook,
:func:`rmdsl.automaton.machine.set_display_renderer`, with
:func:`notebook_svg`. Importing :mod:`rmdsl.render` (and so ``import rmdsl``)
installs it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rmdsl.automaton.machine import set_display_renderer
from rmdsl.errors import RmdslError
from rmdsl.render.graphviz_render import have_dot, render_bytes

if TYPE_CHECKING:  # pragma: no cover
    from rmdsl.automaton.machine import RewardMachine

__all__ = ["install", "notebook_svg"]


def notebook_svg(machine: "RewardMachine") -> str | None:
    """The machine's diagram as an SVG document, or ``None`` when it cannot be drawn.

    ``None`` without Graphviz's ``dot`` program or when ``dot`` fails: IPython
    then shows the machine's text ``repr`` instead. A notebook displays every
    machine a cell returns, so this never raises.
    """
    if not have_dot():
        return None
    try:
        return render_bytes(machine, "svg").decode("utf-8")
    except RmdslError:
        return None


def install() -> None:
    """Makes machines (and compiled tasks) display as their diagram in notebooks."""
    set_display_renderer(notebook_svg)
