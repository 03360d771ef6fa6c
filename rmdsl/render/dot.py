"""Reward machines as Graphviz DOT text, built with the ``graphviz`` package.

:func:`to_digraph` builds a :class:`graphviz.Digraph` (which quotes the
attribute values), :func:`to_dot` is its DOT text. Neither runs Graphviz's
``dot`` program: only laying the graph out (``rmdsl.render.graphviz_render``)
needs it.

The diagram follows automata conventions, with a few cues so that it reads
without a legend:

* the initial state has an arrow from a small dot;
* accepting states have a double border;
* terminal (absorbing) states are filled and carry a second, small line of
  text: ``success`` (terminal and accepting, green), ``fail`` (terminal and not
  accepting, red; edges into it are dashed red) or ``end`` (terminal in a
  machine without acceptance information, such as a legacy machine, grey);
* every edge is labelled ``guard / reward``; parallel edges between the same two
  states are drawn as one arrow with one line per reward (edges that can never
  be taken within the domain are left out), and edges paying a positive
  constant reward are drawn in green;
* laid out left to right, a state whose self-loop label is much wider than the
  state is drawn as a wider ellipse (or box), so that Graphviz keeps other
  edges clear of that label.

Guards are simplified using the machine's domain as don't-cares, so an edge
label may omit literals that the domain makes redundant.

With ``visits`` (:class:`Visits`, e.g. counted by ``rmc eval --trace``) the
diagram is a trace: every state and arrow carries its count (``×12``), an
arrow's width grows with the logarithm of its count (1 to 5 points), and
states and arrows never visited are drawn in light grey. A state's count is
how often the machine entered it (each episode enters its initial state
once); an arrow's is how many steps took it, self-loops included, so a
self-loop's count is the time spent in its state.

Render the text with :func:`rmdsl.render.render` or any Graphviz tool.

Escaping: ``graphviz`` quotes values that are not DOT identifiers and escapes
their double quotes, and :func:`graphviz.escape` makes backslashes literal and
keeps ``<...>`` from being read as an HTML-like label. What it leaves to us,
and :func:`escape_string` adds: Graphviz decodes HTML entities (``&amp;``) even
in plain strings, line breaks must become DOT's ``\\n`` and other control
characters would end up in the drawing. HTML-like labels (the state names)
have no helper in ``graphviz``; :func:`escape_html` escapes their text.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import graphviz

from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Reward

if TYPE_CHECKING:  # pragma: no cover
    from rmdsl.automaton.machine import RewardMachine

__all__ = ["RANKDIRS", "Visits", "to_digraph", "to_dot", "escape_string", "escape_html"]

#: The Graphviz ``rankdir`` values.
RANKDIRS = ("LR", "RL", "TB", "BT")

_FONT = "Helvetica"
_INK = "#333333"
_EDGE = "#555555"
# (fill, border, text) per state kind.
_SUCCESS = ("#d5f0d5", "#2e7d32", "#1b5e20")
_FAIL = ("#f9d6d5", "#c62828", "#8e1b1b")
_END = ("#e6e6e6", "#555555", "#333333")
_ACCEPTING_BORDER = "#2e7d32"
_REWARD_EDGE = "#2e7d32"
_FAIL_EDGE = "#c0504d"
_UNVISITED = "#bbbbbb"
_MAX_PEN = 5.0  # points: the width of the most used arrow of a trace

#: Name :mod:`rmdsl.automaton.raw` gives the sink of legacy machines.
_FALL_OFF = "fall-off"

_GUARD_WIDTH = 32  # wrap long guards at ``|`` beyond this many characters
_TITLE_WIDTH = 72
_LONG_STATE_LABEL = 6  # longer state labels get rounded boxes instead of circles
_EDGE_FONTSIZE = 10
_NODE_WIDTH = 0.6  # inches; about what a short state label's circle takes
_LOOP_OVERHANG = 0.06  # inches a self-loop label may stick out on either side of its state

# Helvetica advance widths (1/1000 em) of printable ASCII, from its AFM metrics;
# used to estimate label widths. Other characters count as 600.
_HELVETICA = dict(
    zip(
        " !\"#$%&'()*+,-./0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_`abcdefghijklmnopqrstuvwxyz{|}~",
        [278, 278, 355, 556, 556, 889, 667, 191, 333, 333, 389, 584, 278, 333, 278, 278]
        + [556] * 10
        + [278, 278, 584, 584, 584, 556, 1015]
        + [667, 667, 722, 722, 667, 611, 778, 722, 278, 500, 667, 556, 833]
        + [722, 778, 667, 778, 722, 667, 611, 722, 667, 944, 667, 667, 611]
        + [278, 278, 278, 469, 556, 333]
        + [556, 556, 500, 556, 556, 278, 556, 556, 222, 222, 500, 222, 833]
        + [556, 556, 556, 556, 333, 500, 278, 556, 500, 722, 500, 500, 500]
        + [334, 260, 334, 584],
    )
)


def _text_width(text: str, fontsize: float) -> float:
    """Estimated width in inches of ``text`` set in Helvetica at ``fontsize`` points."""
    return sum(_HELVETICA.get(ch, 600) for ch in text) * fontsize / 1000 / 72


_ENTITY = re.compile(r"&(?=#?[A-Za-z0-9]+;)")


def escape_string(text: str) -> str:
    """``text`` as the inside of a DOT double-quoted string, shown literally.

    Backslashes are made literal with :func:`graphviz.escape` (so Graphviz's
    ``\\n``/``\\N``-style escapes in the text are not interpreted) and quotes
    are escaped; the ``&`` of anything that looks like an HTML entity
    (``&amp;``) becomes ``&amp;`` (Graphviz decodes entities in plain strings
    too), line breaks become centred DOT line breaks and other control
    characters become spaces. The result is marked as not HTML
    (:func:`graphviz.nohtml`), so ``graphviz`` quotes it as it stands (its
    quoting leaves escaped quotes alone).
    """
    out: list[str] = []
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    for line in lines:
        line = "".join(" " if ord(ch) < 32 or ord(ch) == 127 else ch for ch in line)
        line = _ENTITY.sub("&amp;", line)  # Graphviz decodes entities like &amp; even here
        out.append(graphviz.escape(line).replace('"', '\\"'))
    return graphviz.nohtml("\\n".join(out))


def escape_html(text: str) -> str:
    """``text`` as the text of a Graphviz HTML-like label, shown literally."""
    text = "".join(" " if ord(ch) < 32 or ord(ch) == 127 else ch for ch in text)
    return (
        text.replace("&", "&amp;")
        .replace("<", "&lt;")
        .replace(">", "&gt;")
        .replace('"', "&quot;")
        .replace("'", "&#39;")
    )


def _label(lines: list[str]) -> str:
    """An edge label: one line centred, several lines left-aligned (DOT's ``\\l``)."""
    if len(lines) == 1:
        return escape_string(lines[0])
    return graphviz.nohtml("".join(escape_string(line) + "\\l" for line in lines))


def _wrap_guard(formula: str) -> list[str]:
    """Splits a long sum-of-products formula into lines at ``|``."""
    if len(formula) <= _GUARD_WIDTH or " | " not in formula:
        return [formula]
    lines: list[str] = []
    current = ""
    for term in formula.split(" | "):
        if not current:
            current = term
        elif len(current) + 3 + len(term) <= _GUARD_WIDTH:
            current += " | " + term
        else:
            lines.append(current + " |")
            current = term
    lines.append(current)
    return lines


@dataclass(frozen=True)
class Visits:
    """How often each state and arrow of a machine was visited (see the module docstring).

    Attributes:
        states: State index -> how often the machine entered it.
        edges: ``(source, target)`` -> how many steps took that arrow.
        episodes: How many episodes were counted (shown in the title).
    """

    states: Mapping[int, int] = field(default_factory=dict)
    edges: Mapping[tuple[int, int], int] = field(default_factory=dict)
    episodes: int = 0

    def steps_in(self) -> dict[int, int]:
        """State index -> the steps taken while the machine was in it (its arrows out, self-loops included)."""
        steps: dict[int, int] = {}
        for (u, _), n in self.edges.items():
            steps[u] = steps.get(u, 0) + n
        return steps


def _times(n: int) -> str:
    return f"\u00d7{n}"


def _state_kind(machine: "RewardMachine", u: int) -> str | None:
    """``success``/``fail``/``end`` for terminal states, else ``None``."""
    if u not in machine.terminal:
        return None
    if u in machine.accepting:
        return "success"
    if machine.accepting or machine.state_label(u) == _FALL_OFF:
        return "fail"
    return "end"


def to_digraph(
    machine: "RewardMachine",
    *,
    title: str | None = None,
    rankdir: str = "LR",
    show_state_names: bool = True,
    visits: Visits | None = None,
) -> graphviz.Digraph:
    """The machine as a :class:`graphviz.Digraph` (see :func:`to_dot` for the arguments).

    The graph can be changed before it is laid out (e.g.
    ``graph.graph_attr["dpi"] = "144"``); its ``source`` is :func:`to_dot`'s text.

    Raises:
        ValueError: ``rankdir`` is not a Graphviz layout direction.
    """
    rankdir = rankdir.upper() if isinstance(rankdir, str) else rankdir
    if rankdir not in RANKDIRS:
        raise ValueError(f"rankdir must be one of {', '.join(RANKDIRS)}, not {rankdir!r}")
    caption = machine.name if title is None else title
    if visits is not None:
        counted = f"visits in {visits.episodes} episode{'' if visits.episodes == 1 else 's'}"
        caption = f"{caption}: {counted}" if caption else counted
    labels = [machine.state_label(u) if show_state_names else f"u{u}" for u in machine.states]
    boxes = any(len(label) > _LONG_STATE_LABEL for label in labels)
    kinds = [_state_kind(machine, u) for u in machine.states]

    # Attributes go in as lists of pairs: graphviz keeps their order (it sorts plain dicts).
    dot = graphviz.Digraph("reward_machine")
    graph = [
        ("rankdir", rankdir),
        ("fontname", _FONT),
        ("fontsize", "14"),
        ("fontcolor", _INK),
        ("nodesep", "0.35"),
        ("ranksep", "0.5"),
        ("pad", "0.25"),
        ("bgcolor", "white"),
    ]
    if caption:
        wrapped = "\n".join(
            "\n".join(textwrap.wrap(line, _TITLE_WIDTH, break_on_hyphens=False)) for line in caption.splitlines()
        )
        graph += [("label", escape_string(wrapped)), ("labelloc", "t"), ("labeljust", "c")]
    dot.attr("graph", _attributes=graph)
    node_shape = ("box", "rounded,filled") if boxes else ("circle", "filled")
    dot.attr(
        "node",
        _attributes=[
            ("shape", node_shape[0]),
            ("style", node_shape[1]),
            ("fillcolor", "white"),
            ("color", _INK),
            ("fontcolor", _INK),
            ("fontname", _FONT),
            ("fontsize", "12"),
            ("penwidth", "1.2"),
            ("margin", "0.06,0.04" if boxes else "0.04"),
        ],
    )
    dot.attr(
        "edge",
        _attributes=[
            ("color", _EDGE),
            ("fontcolor", _INK),
            ("fontname", _FONT),
            ("fontsize", str(_EDGE_FONTSIZE)),
            ("arrowsize", "0.7"),
            ("penwidth", "1.0"),
        ],
    )

    # Edge labels: one arrow per (source, target), one line per distinct reward.
    grouped: dict[tuple[int, int], dict[Reward, Guard]] = {}
    for e in machine.edges:
        by_reward = grouped.setdefault((e.source, e.target), {})
        by_reward[e.reward] = by_reward.get(e.reward, Guard.false()) | e.guard
    edge_labels: dict[tuple[int, int], tuple[list[str], bool]] = {}
    for (s, t), by_reward in sorted(grouped.items()):
        label_lines: list[str] = []
        pays = False
        for reward in sorted(by_reward):
            if (by_reward[reward] & machine.domain).is_false():
                continue  # can never be taken
            formula = by_reward[reward].to_formula(machine.domain, order=machine.propositions)
            guard_lines = _wrap_guard(formula)
            tail = f" / {reward}"
            if len(guard_lines) > 1 and len(guard_lines[-1]) + len(tail) > _GUARD_WIDTH + 8:
                guard_lines.append("/" + tail[2:])
            else:
                guard_lines[-1] += tail
            # Continuation lines are indented (labels of several lines are left-aligned).
            label_lines += guard_lines[:1] + ["    " + line for line in guard_lines[1:]]
            pays = pays or reward.constant > 0
        if label_lines:
            edge_labels[(s, t)] = (label_lines, pays)
    sideways = rankdir in ("LR", "RL")

    # Initial marker: a small dot with an arrow into the initial state.
    dot.node(
        "__start",
        _attributes=[
            ("shape", "point"),
            ("width", "0.09"),
            ("height", "0.09"),
            ("style", "filled"),
            ("fillcolor", _INK),
            ("label", ""),
            ("tooltip", "start"),
        ],
    )
    dot.edge(
        "__start", f"s{machine.initial}", _attributes=[("penwidth", "1.4"), ("arrowsize", "0.8"), ("tooltip", "start")]
    )

    for u in machine.states:
        kind = kinds[u]
        text = escape_html(labels[u])
        attrs: list[tuple[str, str]] = []
        if kind is not None and kind != labels[u]:
            text += f'<BR/><FONT POINT-SIZE="9">{kind}</FONT>'
        entered = visits.states.get(u, 0) if visits is not None else None
        if entered is not None:
            text += f'<BR/><FONT POINT-SIZE="9">{escape_html(_times(entered))}</FONT>'
        attrs.append(("label", f"<{text}>"))  # graphviz passes <...> through as an HTML-like label
        loop = edge_labels.get((u, u))
        if sideways and loop is not None:
            # Left to right, Graphviz puts a self-loop's label above the state
            # but reserves no room for its width, so edges leaving nearby states
            # cut through it. Widening the state to the label reserves that room.
            # A little overhang is harmless, so short labels leave circles alone.
            need = max(_text_width(line, _EDGE_FONTSIZE) for line in loop[0]) - 2 * _LOOP_OVERHANG
            if need > _NODE_WIDTH:
                attrs += [("shape", "box" if boxes else "ellipse"), ("width", f"{need:.2f}")]
        if kind is not None:
            fill, border, ink = {"success": _SUCCESS, "fail": _FAIL, "end": _END}[kind]
            attrs += [("fillcolor", fill), ("color", border), ("fontcolor", ink), ("penwidth", "1.6")]
        elif u in machine.accepting:
            attrs.append(("color", _ACCEPTING_BORDER))
        if entered == 0:
            attrs += [("color", _UNVISITED), ("fontcolor", _UNVISITED)]
        if u in machine.accepting:
            attrs.append(("peripheries", "2"))
        attrs.append(("tooltip", escape_string(labels[u] + (f" ({kind})" if kind else ""))))
        dot.node(f"s{u}", _attributes=attrs)

    most = max((visits.edges.get(k, 0) for k in edge_labels), default=0) if visits is not None else 0
    for (s, t), (label_lines, pays) in edge_labels.items():
        taken = visits.edges.get((s, t), 0) if visits is not None else None
        if taken is not None:
            label_lines = label_lines + [_times(taken)]
        if s == t and not sideways:
            label_lines = [" " + line for line in label_lines]  # keep clear of the loop's arrowhead
        attrs = [("label", _label(label_lines))]
        if kinds[t] == "fail" and s != t:
            attrs += [("color", _FAIL_EDGE), ("fontcolor", _FAIL_EDGE), ("style", "dashed")]
        elif pays:
            attrs += [("color", _REWARD_EDGE), ("fontcolor", _REWARD_EDGE), ("penwidth", "1.5")]
        if taken == 0:
            attrs += [("color", _UNVISITED), ("fontcolor", _UNVISITED), ("penwidth", "1.0")]
        elif taken is not None:
            # Logarithmic: a loop taken a thousand times a step would dwarf an edge taken once.
            width = 1.0 + (_MAX_PEN - 1.0) * math.log1p(taken) / math.log1p(most)
            attrs.append(("penwidth", f"{width:.2f}"))
        attrs.append(("tooltip", escape_string(f"{labels[s]} -> {labels[t]}")))
        dot.edge(f"s{s}", f"s{t}", _attributes=attrs)
    return dot


def to_dot(
    machine: "RewardMachine",
    *,
    title: str | None = None,
    rankdir: str = "LR",
    show_state_names: bool = True,
    visits: Visits | None = None,
) -> str:
    """The machine as Graphviz DOT text.

    The output is deterministic: the same machine gives the same text.

    Args:
        machine: The reward machine to draw.
        title: Caption above the diagram; defaults to the machine's name, and
            ``""`` draws none.
        rankdir: Graphviz layout direction: ``"LR"`` (default), ``"RL"``,
            ``"TB"`` or ``"BT"``.
        show_state_names: Label states with their descriptive names
            (:meth:`~rmdsl.automaton.machine.RewardMachine.state_label`); when
            false, states are labelled ``u0``, ``u1``, ... by index.
        visits: Draw a trace: visit counts on states and arrows (see the
            module docstring).

    Raises:
        ValueError: ``rankdir`` is not a Graphviz layout direction.
    """
    return to_digraph(machine, title=title, rankdir=rankdir, show_state_names=show_state_names, visits=visits).source
