"""YAML that cannot explode: documents whose aliases expand past a budget are refused before they are built.

``yaml.safe_load`` builds every alias's value in full: a 507-byte file with
nine levels of ``[*a, *a, ...]`` (an "alias bomb") becomes billions of
values, hangs its reader and takes gigabytes. Every YAML rmdsl reads (study
files, config files, ``--set`` values, a run's stored ``config.yaml``)
goes through :func:`expanded_size` first: the document's size with every
alias expanded, counted once per node, so the check itself is linear in
the text. The budget, :data:`MAX_EXPANDED`, is thousands of times what any
real file needs.
"""

from __future__ import annotations

from typing import Any

import yaml

__all__ = ["MAX_EXPANDED", "TooLarge", "expanded_size", "safe_load"]

#: Largest document accepted once aliases are expanded, in values plus scalar characters.
MAX_EXPANDED = 1_000_000


class TooLarge(ValueError):
    """A YAML document larger than :data:`MAX_EXPANDED` once its aliases are expanded."""

    def __init__(self) -> None:
        super().__init__(f"its aliases expand to more than {MAX_EXPANDED:,} values and characters (an alias bomb?)")


def expanded_size(node: yaml.Node, limit: int = MAX_EXPANDED) -> int:
    """The size of a composed document with every alias expanded (values plus scalar characters), capped past ``limit``.

    Each node's size is computed once (aliases share nodes), children before
    parents, iteratively (a deep document must not exhaust the stack). A
    document that contains itself (``&a [*a]``) has no finite size.
    """
    size: dict[int, int] = {}
    open_: set[int] = set()  # nodes whose children are being sized: meeting one again is a cycle
    todo: list[tuple[yaml.Node, bool]] = [(node, False)]
    while todo:
        n, children_done = todo.pop()
        if id(n) in size:
            continue
        kids = ([x for pair in n.value for x in pair] if isinstance(n, yaml.MappingNode)
                else list(n.value) if isinstance(n, yaml.SequenceNode) else [])
        if not children_done:
            if id(n) in open_ or any(id(k) in open_ for k in kids):
                return limit + 1  # an alias inside its own anchor (&a [*a]) expands without end
            open_.add(id(n))
            todo.append((n, True))
            todo.extend((k, False) for k in kids if id(k) not in size)
            continue
        open_.discard(id(n))
        own = 1 + (len(n.value) if isinstance(n, yaml.ScalarNode) else 0)
        size[id(n)] = min(limit + 1, own + sum(size.get(id(k), 0) for k in kids))
    return size[id(node)]


def safe_load(text: str) -> Any:
    """``yaml.safe_load(text)``, refusing a document that expands past :data:`MAX_EXPANDED`.

    Raises:
        yaml.YAMLError: Not valid YAML.
        TooLarge: Its aliases expand past the budget.
    """
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if expanded_size(node) > MAX_EXPANDED:
            raise TooLarge()
        return loader.construct_document(node)
    finally:
        loader.dispose()
