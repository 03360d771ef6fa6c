"""Drawing reward machines: DOT text, and SVG/PNG/PDF through Graphviz.

::

    from rmdsl.render import render, to_dot
    render(machine, "task1.svg")            # needs Graphviz's ``dot`` binary
    render(machine, "task1.dot")            # plain text, needs nothing
    text = to_dot(machine)                  # the DOT text itself

See :func:`rmdsl.render.dot.to_dot` for what the diagrams show. Importing this
package also makes machines and compiled tasks show as their diagram in
Jupyter notebooks (:mod:`rmdsl.render.notebook`).
"""

from rmdsl.render import notebook
from rmdsl.render.dot import to_digraph, to_dot
from rmdsl.render.graphviz_render import SUPPORTED_FORMATS, have_dot, render, render_bytes

notebook.install()

__all__ = ["SUPPORTED_FORMATS", "have_dot", "render", "render_bytes", "to_digraph", "to_dot"]
