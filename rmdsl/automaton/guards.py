"""Guards: propositional formulas over propositions, as canonical BDDs.

A :class:`Guard` is an immutable Boolean function of proposition names. All
guards live in one process-wide BDD manager, so guards of different machines
can be combined and compared directly (``==`` is semantic equivalence).

That manager orders its variables by when they were first used in the process,
so nothing shown to a user may depend on its order: printed formulas
(:meth:`Guard.cover`, :meth:`Guard.to_formula`) and witnesses
(:meth:`Guard.witness`) are computed in a private manager whose order is the
caller's (a machine's propositions), then the names sorted. The same guard
thus prints the same way whatever else the process compiled before.

A guard is evaluated on a *valuation*, the set of true propositions;
:func:`label_set` checks that a value given as one is a set of names.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

from rmdsl.automaton.bdd import BDD, FALSE, TRUE

_MANAGER = BDD()


def manager() -> BDD:
    """The BDD manager every :class:`Guard` lives in."""
    return _MANAGER


class Guard:
    """A propositional formula over proposition names.

    Build guards with :meth:`var`, :meth:`true`, :meth:`false` and the
    operators ``&``, ``|``, ``~`` (not), ``>>`` (implies).
    """

    __slots__ = ("node",)

    def __init__(self, node: int) -> None:
        self.node = node

    # -- construction -----------------------------------------------------
    @staticmethod
    def var(name: str) -> "Guard":
        """The guard that holds iff proposition ``name`` is true."""
        return Guard(_MANAGER.var(name))

    @staticmethod
    def true() -> "Guard":
        """The guard that always holds."""
        return Guard(TRUE)

    @staticmethod
    def false() -> "Guard":
        """The guard that never holds."""
        return Guard(FALSE)

    @staticmethod
    def cube(literals: Mapping[str, bool]) -> "Guard":
        """The conjunction of literals, e.g. ``{"a": True, "b": False}``."""
        return Guard(_MANAGER.cube(literals))

    @staticmethod
    def valuation(true_props: Iterable[str], propositions: Iterable[str]) -> "Guard":
        """The guard that holds exactly for one valuation of ``propositions``."""
        true_set = set(true_props)
        return Guard.cube({p: p in true_set for p in propositions})

    @staticmethod
    def of_valuations(propositions: Sequence[str], rows: Iterable[Sequence[bool]]) -> "Guard":
        """The guard that holds exactly on the given valuations of ``propositions``.

        Args:
            propositions: The propositions the rows assign.
            rows: One bool per proposition, per valuation.
        """
        return Guard(_MANAGER.valuations(list(propositions), [list(r) for r in rows]))

    @staticmethod
    def any_of(guards: Iterable["Guard"]) -> "Guard":
        """Disjunction of guards."""
        return Guard(_MANAGER.or_all([g.node for g in guards]))

    @staticmethod
    def all_of(guards: Iterable["Guard"]) -> "Guard":
        """Conjunction of guards."""
        return Guard(_MANAGER.and_all([g.node for g in guards]))

    @staticmethod
    def at_most_one(names: Iterable[str]) -> "Guard":
        """The guard that no two of ``names`` hold together."""
        names = list(names)
        result = Guard.true()
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                result = result & ~(Guard.var(a) & Guard.var(b))
        return result

    # -- operators --------------------------------------------------------
    def __and__(self, other: "Guard") -> "Guard":
        return Guard(_MANAGER.and_(self.node, other.node))

    def __or__(self, other: "Guard") -> "Guard":
        return Guard(_MANAGER.or_(self.node, other.node))

    def __invert__(self) -> "Guard":
        return Guard(_MANAGER.not_(self.node))

    def __rshift__(self, other: "Guard") -> "Guard":
        return Guard(_MANAGER.implies(self.node, other.node))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Guard) and other.node == self.node

    def __hash__(self) -> int:
        return hash(("Guard", self.node))

    def __reduce__(self):
        # Node ids are only meaningful in this process's manager; pickle the
        # function itself (an exact cover) so guards survive spawn/forkserver.
        return (_guard_from_cover, (self.cover(),))

    def __bool__(self) -> bool:
        raise TypeError("a Guard has no truth value; use is_false()/is_true() or evaluate()")

    # -- queries ----------------------------------------------------------
    def is_false(self) -> bool:
        """Whether the guard is unsatisfiable."""
        return self.node == FALSE

    def is_true(self) -> bool:
        """Whether the guard is valid."""
        return self.node == TRUE

    def implies(self, other: "Guard") -> bool:
        """Whether every valuation satisfying ``self`` satisfies ``other``."""
        return (self & ~other).is_false()

    def evaluate(self, true_props: "set[str] | frozenset[str]") -> bool:
        """Evaluates the guard where exactly ``true_props`` hold."""
        return _MANAGER.evaluate(self.node, true_props)

    @property
    def support(self) -> frozenset[str]:
        """The propositions the guard depends on."""
        return _MANAGER.support(self.node)

    def witness(self) -> frozenset[str] | None:
        """A set of true propositions satisfying the guard (``None`` if none).

        The witness is canonical: of the satisfying valuations, the one that
        is false on the first proposition possible (in name order), then on
        the next, and so on; so it is small and the same in every process.
        """
        local, (node,) = _canonical((self.node,), ())
        assignment = local.pick(node)
        if assignment is None:
            return None
        return frozenset(p for p, v in assignment.items() if v)

    def rename(self, mapping: Mapping[str, str]) -> "Guard":
        """The same formula with propositions renamed."""
        if not mapping:
            return self
        return Guard(_MANAGER.compose(self.node, {a: _MANAGER.var(b) for a, b in mapping.items()}))

    def count(self, propositions: Iterable[str]) -> int:
        """How many valuations of ``propositions`` satisfy the guard."""
        props = tuple(dict.fromkeys(propositions))
        for p in props:
            _MANAGER.declare(p)
        missing = self.support - set(props)
        if missing:
            raise ValueError(f"guard depends on {sorted(missing)} outside the given propositions")
        return _MANAGER.count(self.node, props)

    # -- display ----------------------------------------------------------
    def cover(self, care: "Guard | None" = None, order: Iterable[str] | None = None) -> list[dict[str, bool]]:
        """A prime, irredundant sum-of-products cover of the guard.

        Args:
            care: Valuations that can occur; the cover may differ from the
                guard outside them (don't-cares), which keeps it short.
            order: Propositions in the order to favour (e.g. a machine's);
                others follow by name. The cover depends only on the guard,
                ``care`` and ``order``, never on the process's BDD order.

        Returns:
            Cubes (proposition -> required value); an empty list is false,
            ``[{}]`` is true.
        """
        return sop_cover(self.node, TRUE if care is None else care.node, order)

    def to_formula(self, care: "Guard | None" = None, order: Iterable[str] | None = None) -> str:
        """The guard as a short formula string, e.g. ``"a & !b | c"`` (canonical, see :meth:`cover`).

        A conjunction of many small constraints (a domain such as ``p1 -> p0``,
        ``p2 -> p1``, ...) has long cubes but a short negation, so when the
        cover has several cubes the negated form ``!(...)`` is printed if it is
        shorter.
        """
        order = tuple(order or ())
        text = format_cover(self.cover(care, order), order)
        if " | " in text:
            negated = "!(" + format_cover((~self).cover(care, order), order) + ")"
            if len(negated) < len(text):
                return negated
        return text

    def __str__(self) -> str:
        return self.to_formula()

    def __repr__(self) -> str:
        return f"Guard({self.to_formula()!r})"


def label_set(labels: Iterable[str]) -> frozenset[str]:
    """One valuation: the set of true proposition names.

    A string is refused rather than read as a set of letters: ``"ab"`` would
    otherwise silently mean ``{"a", "b"}``, and a proposition ``"ab"`` false.

    Raises:
        TypeError: ``labels`` is a string, bytes or a mapping, not iterable, or holds
            something other than strings.
    """
    if isinstance(labels, (str, bytes)):
        raise TypeError(
            f"labels must be a set of proposition names, not the string {labels!r}: "
            f"pass {{{labels!r}}} for the one proposition, or a set of names"
        )
    if isinstance(labels, Mapping):
        # A dict would be read as its keys, silently ignoring {"b": False}'s value.
        raise TypeError(
            f"labels must be a set of proposition names, not a {type(labels).__name__} {labels!r}: "
            "pass the set of the true propositions, e.g. {'a'}"
        )
    try:
        out = frozenset(labels)
    except TypeError:
        raise TypeError(f"labels must be a set of proposition names, not {type(labels).__name__} {labels!r}") from None
    for name in out:
        if not isinstance(name, str):
            raise TypeError(f"labels must be proposition names (strings), got {type(name).__name__} {name!r}")
    return out


def _guard_from_cover(cubes: list[dict[str, bool]]) -> Guard:
    return Guard.any_of(Guard.cube(c) for c in cubes)


def _canonical(nodes: tuple[int, ...], order: Iterable[str]) -> tuple[BDD, tuple[int, ...]]:
    """``nodes`` rebuilt in a fresh manager ordered by ``order``, then by name.

    Whatever is computed from the result depends on the functions and the
    order only, not on the process-wide manager's variable order.
    """
    support: set[str] = set()
    for n in nodes:
        support |= _MANAGER.support(n)
    first = [p for p in dict.fromkeys(order) if p in support]
    local = BDD()
    for name in first + sorted(support - set(first)):
        local.declare(name)
    memo: dict[int, int] = {}
    return local, tuple(_MANAGER.translate(n, local, memo=memo) for n in nodes)


def sop_cover(on: int, care: int, order: Iterable[str] | None = None) -> list[dict[str, bool]]:
    """Espresso-style expand/irredundant cover of ``on`` with don't-cares ``!care``.

    The cover is exact on ``care``: ``cover & care == on & care``. It is
    computed in a private manager ordered by ``order`` (then by name), so it
    is canonical: a function of ``on``, ``care`` and ``order`` alone.
    """
    m, (on, care) = _canonical((on, care), order or ())
    lower = m.and_(on, care)
    if lower == FALSE:
        return []
    upper = m.or_(on, m.not_(care))  # a cube may grow as long as it stays inside
    if upper == TRUE:
        return [{}]
    cubes = m.isop(lower, upper)
    # Expand each cube to a prime: drop literals while it stays inside the
    # upper bound, later-ordered ones first so early propositions are kept.
    outside = m.not_(upper)
    for i, cube in enumerate(cubes):
        for name in sorted(cube, key=lambda n: -(m.level_of(n) or 0)):
            trial = {k: v for k, v in cube.items() if k != name}
            if not m.intersects_cube(outside, trial):
                cube = trial
        cubes[i] = cube
    # Expanded cubes may cover others: drop those, longest first (a few cubes
    # in practice; the check is quadratic, so very long covers keep them).
    if len(cubes) <= 64:
        nodes = [m.cube(c) for c in cubes]
        keep = list(range(len(cubes)))
        for i in sorted(range(len(cubes)), key=lambda i: len(cubes[i]), reverse=True):
            others = m.or_all([nodes[j] for j in keep if j != i])
            if m.and_(lower, m.not_(others)) == FALSE:
                keep.remove(i)
        cubes = [cubes[i] for i in keep]
    result: list[dict[str, bool]] = []
    for cube in cubes:  # identical cubes can arise from different branches
        if cube not in result:
            result.append(cube)
    return result


def format_cover(cubes: list[dict[str, bool]], order: Iterable[str] | None = None) -> str:
    """Formats a sum-of-products cover, e.g. ``a & !b | c``."""
    if not cubes:
        return "false"
    if any(not c for c in cubes):
        return "true"
    rank = {p: i for i, p in enumerate(order or ())}

    def key(name: str) -> tuple[int, str]:
        return (rank.get(name, len(rank)), name)

    terms = []
    for cube in sorted(cubes, key=lambda c: (sorted(key(p) for p in c), [not c[p] for p in sorted(c, key=key)])):
        lits = [("" if cube[p] else "!") + p for p in sorted(cube, key=key)]
        terms.append(" & ".join(lits))
    return " | ".join(terms)
