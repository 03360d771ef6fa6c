"""Drawing reward machines: DOT text, and SVG/PNG/PDF through Graphviz.

::

    from rmdsl.render import render
    render(machine, "task1.svg")            # needs Graphviz's ``dot`` binary
    render(machine, "task1.dot")            # plain text, needs nothing

See :func:`rmdsl.automaton.dot.to_dot` for what the diagrams show.
"""

from rmdsl.render.graphviz_render import SUPPORTED_FORMATS, have_dot, render

__all__ = ["SUPPORTED_FORMATS", "have_dot", "render"]
