"""YAML whose every value knows its line: the study file's errors point at the entry.

``yaml.safe_load`` forgets where a value came from, so a bad entry could
only be named, not located. Here the text is *composed* into PyYAML's node
tree (which keeps start marks) and read through :class:`Node`, a thin view
that converts scalars and plain subtrees with PyYAML's own safe constructor
(so ``3e6``, ``true``, ``[64, 64]`` mean what they mean in ``safe_load``)
and turns any problem into a :class:`~rmdsl.errors.SourceError` at the
node's ``file:line:col``.

Deliberate departures from ``safe_load``: a key written twice in one mapping
is an error at the second one (``safe_load`` keeps the last silently, which
in a study file would silently drop a grid entry); merge keys (``<<: *x``)
still work and may be overridden by the mapping's own keys, as in YAML.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import yaml

from rmdsl.errors import SourceError, Span
from rmdsl.runs.bounded_yaml import MAX_EXPANDED, TooLarge, expanded_size

__all__ = ["Node", "compose"]

#: Deepest nesting accepted (a study file is three or four levels deep).
MAX_DEPTH = 64


class Node:
    """One YAML node, with the source it came from (for errors).

    Attributes:
        raw: PyYAML's node.
        text: The whole source text.
        filename: Its file name, for ``file:line:col``.
    """

    def __init__(self, raw: yaml.Node, loader: yaml.SafeLoader, text: str, filename: str) -> None:
        self.raw = raw
        self._loader = loader
        self.text = text
        self.filename = filename

    # -- where ------------------------------------------------------------------
    @property
    def span(self) -> Span:
        """Where the node starts and ends (1-based)."""
        s, e = self.raw.start_mark, self.raw.end_mark
        return Span(s.line + 1, s.column + 1, e.line + 1, e.column + 1)

    @property
    def line(self) -> int:
        return self.raw.start_mark.line + 1

    def error(self, message: str, hint: str | None = None) -> SourceError:
        """A :class:`SourceError` located at this node."""
        return SourceError(message, text=self.text, filename=self.filename, span=self.span, hint=hint)

    # -- what ---------------------------------------------------------------------
    @property
    def kind(self) -> str:
        """``"mapping"``, ``"sequence"`` or ``"scalar"``."""
        if isinstance(self.raw, yaml.MappingNode):
            return "mapping"
        if isinstance(self.raw, yaml.SequenceNode):
            return "sequence"
        return "scalar"

    def value(self) -> Any:
        """The node as ``safe_load`` would give it (a subtree converted whole).

        Raises:
            SourceError: PyYAML cannot construct it (e.g. an unknown tag, an
                integer of thousands of digits).
        """
        try:
            return self._loader.construct_object(self.raw, deep=True)
        except (yaml.YAMLError, ValueError, RecursionError) as exc:
            detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise self.error(f"cannot read this value: {detail}") from None

    def items(self) -> Iterator[tuple[str, Node, Node]]:
        """``(key, key node, value node)`` of a mapping, in order.

        Raises:
            SourceError: Not a mapping, a key that is not text, or a key
                written twice (at the second one).
        """
        if self.kind != "mapping":
            raise self.error(f"expected a mapping (key: value lines), got a {self.kind}")
        seen: dict[str, int] = {}
        own = list(self.raw.value)
        for k, _ in own:
            if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                key = Node(k, self._loader, self.text, self.filename)
                name = key.value()
                if isinstance(name, str) and name in seen:
                    raise key.error(f"{name!r} is given twice in this mapping (first on line {seen[name]})")
                if isinstance(name, str):
                    seen[name] = key.line
        # Merge keys first (YAML's rule: the mapping's own keys override merged ones).
        try:
            self._loader.flatten_mapping(self.raw)
        except yaml.YAMLError as exc:
            raise self.error(f"bad merge key: {str(exc).splitlines()[0]}") from None
        pairs: dict[str, tuple[Node, Node]] = {}
        for k, v in self.raw.value:
            key = Node(k, self._loader, self.text, self.filename)
            name = key.value() if key.kind == "scalar" else None
            if not isinstance(name, str):
                raise key.error(f"keys are names, got {name!r}" if key.kind == "scalar" else "keys are names")
            pairs[name] = (key, Node(v, self._loader, self.text, self.filename))
        for name, (key, value) in pairs.items():
            yield name, key, value

    def sequence(self) -> list[Node]:
        """The items of a sequence.

        Raises:
            SourceError: Not a sequence.
        """
        if self.kind != "sequence":
            raise self.error(f"expected a list (lines starting with '- ', or [a, b]), got a {self.kind}")
        return [Node(v, self._loader, self.text, self.filename) for v in self.raw.value]


def _depth(node: yaml.Node) -> int:
    """Nesting depth, iteratively (a hostile file must not exhaust the stack here)."""
    best, todo, seen = 0, [(node, 1)], set()
    while todo:
        n, d = todo.pop()
        if id(n) in seen:  # an alias points back at an anchor already counted
            continue
        seen.add(id(n))
        best = max(best, d)
        if d > MAX_DEPTH:
            return d
        if isinstance(n, yaml.MappingNode):
            todo.extend((x, d + 1) for pair in n.value for x in pair)
        elif isinstance(n, yaml.SequenceNode):
            todo.extend((x, d + 1) for x in n.value)
    return best


def compose(text: str, filename: str) -> Node | None:
    """The node tree of one YAML document, or ``None`` for an empty one.

    Raises:
        SourceError: Not valid YAML (at the position PyYAML reports), more
            than one document, nested deeper than :data:`MAX_DEPTH`, or
            larger than :data:`MAX_EXPANDED` once its aliases are expanded.
    """
    loader = yaml.SafeLoader(text)
    try:
        raw = loader.get_single_node()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        span = Span(mark.line + 1, mark.column + 1) if mark is not None else None
        what = exc.problem or exc.context or "not valid YAML"
        raise SourceError(f"not valid YAML: {what}", text=text, filename=filename, span=span) from None
    except yaml.YAMLError as exc:
        raise SourceError(f"not valid YAML: {exc}", text=text, filename=filename) from None
    except RecursionError:
        raise SourceError("not valid YAML: nested too deeply", text=text, filename=filename) from None
    if raw is None:
        return None
    if _depth(raw) > MAX_DEPTH:
        raise SourceError(f"nested more than {MAX_DEPTH} levels deep", text=text, filename=filename)
    if expanded_size(raw) > MAX_EXPANDED:
        raise SourceError(str(TooLarge()), text=text, filename=filename,
                          hint="a study file needs few aliases; write the values out")
    return Node(raw, loader, text, filename)
