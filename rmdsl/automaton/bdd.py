"""A small reduced ordered binary decision diagram (ROBDD) package.

Guards of reward machines, domain constraints and the states of the LTLf
construction are Boolean functions; BDDs make them canonical (equal functions
are the same node), so equality tests, emptiness checks and witnesses are cheap
and exact. Nodes are plain integers owned by a :class:`BDD` manager; ``0`` is
false and ``1`` is true.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

FALSE = 0
TRUE = 1
_TERMINAL_LEVEL = 1 << 30


class BDD:
    """A BDD manager: a variable order plus a table of unique nodes.

    Variables are ordered by the time they are first declared. Nodes from one
    manager must never be mixed with nodes of another.
    """

    def __init__(self) -> None:
        self._names: list[str] = []
        self._levels: dict[str, int] = {}
        # Node id -> (level, low child, high child); 0 and 1 are the terminals.
        self._level: list[int] = [_TERMINAL_LEVEL, _TERMINAL_LEVEL]
        self._lo: list[int] = [0, 1]
        self._hi: list[int] = [0, 1]
        self._unique: dict[tuple[int, int, int], int] = {}
        self._ite_cache: dict[tuple[int, int, int], int] = {}

    # -- variables -------------------------------------------------------
    def declare(self, name: str) -> int:
        """Declares ``name`` (idempotent) and returns its level."""
        level = self._levels.get(name)
        if level is None:
            level = len(self._names)
            self._names.append(name)
            self._levels[name] = level
        return level

    def var(self, name: str) -> int:
        """The node of the function that is true iff ``name`` is true."""
        return self._mk(self.declare(name), FALSE, TRUE)

    def level_of(self, name: str) -> int | None:
        """The level of a declared variable, or ``None``."""
        return self._levels.get(name)

    def name_at(self, level: int) -> str:
        """The variable name at ``level``."""
        return self._names[level]

    @property
    def variables(self) -> tuple[str, ...]:
        """All declared variables in order."""
        return tuple(self._names)

    # -- node access -----------------------------------------------------
    def level(self, u: int) -> int:
        """The level of node ``u`` (a huge number for terminals)."""
        return self._level[u]

    def low(self, u: int) -> int:
        """The child of ``u`` for its variable false."""
        return self._lo[u]

    def high(self, u: int) -> int:
        """The child of ``u`` for its variable true."""
        return self._hi[u]

    def _mk(self, level: int, lo: int, hi: int) -> int:
        if lo == hi:
            return lo
        key = (level, lo, hi)
        u = self._unique.get(key)
        if u is None:
            u = len(self._level)
            self._level.append(level)
            self._lo.append(lo)
            self._hi.append(hi)
            self._unique[key] = u
        return u

    # -- Boolean operations ---------------------------------------------
    def ite(self, f: int, g: int, h: int) -> int:
        """If-then-else: ``(f & g) | (!f & h)``."""
        if f == TRUE:
            return g
        if f == FALSE:
            return h
        if g == h:
            return g
        if g == TRUE and h == FALSE:
            return f
        key = (f, g, h)
        cached = self._ite_cache.get(key)
        if cached is not None:
            return cached
        lv = self._level
        top = min(lv[f], lv[g], lv[h])
        f0, f1 = (self._lo[f], self._hi[f]) if lv[f] == top else (f, f)
        g0, g1 = (self._lo[g], self._hi[g]) if lv[g] == top else (g, g)
        h0, h1 = (self._lo[h], self._hi[h]) if lv[h] == top else (h, h)
        result = self._mk(top, self.ite(f0, g0, h0), self.ite(f1, g1, h1))
        self._ite_cache[key] = result
        return result

    def not_(self, f: int) -> int:
        """Negation."""
        return self.ite(f, FALSE, TRUE)

    def and_(self, f: int, g: int) -> int:
        """Conjunction."""
        return self.ite(f, g, FALSE)

    def or_(self, f: int, g: int) -> int:
        """Disjunction."""
        return self.ite(f, TRUE, g)

    def implies(self, f: int, g: int) -> int:
        """Implication ``f -> g``."""
        return self.ite(f, g, TRUE)

    def iff(self, f: int, g: int) -> int:
        """Equivalence ``f <-> g``."""
        return self.ite(f, g, self.not_(g))

    def and_all(self, nodes: "Iterator[int] | list[int] | tuple[int, ...]") -> int:
        """Conjunction of many nodes (true for none)."""
        result = TRUE
        for u in nodes:
            result = self.and_(result, u)
            if result == FALSE:
                break
        return result

    def or_all(self, nodes: "Iterator[int] | list[int] | tuple[int, ...]") -> int:
        """Disjunction of many nodes (false for none)."""
        result = FALSE
        for u in nodes:
            result = self.or_(result, u)
            if result == TRUE:
                break
        return result

    def cube(self, literals: Mapping[str, bool]) -> int:
        """The conjunction of the given literals."""
        result = TRUE
        for name, value in literals.items():
            v = self.var(name)
            result = self.and_(result, v if value else self.not_(v))
        return result

    # -- queries ----------------------------------------------------------
    def evaluate(self, u: int, true_vars: "set[str] | frozenset[str]") -> bool:
        """Evaluates ``u`` where exactly the variables in ``true_vars`` hold."""
        names = self._names
        while u > TRUE:
            u = self._hi[u] if names[self._level[u]] in true_vars else self._lo[u]
        return u == TRUE

    def support(self, u: int) -> frozenset[str]:
        """The variables ``u`` depends on."""
        seen: set[int] = set()
        levels: set[int] = set()
        stack = [u]
        while stack:
            n = stack.pop()
            if n <= TRUE or n in seen:
                continue
            seen.add(n)
            levels.add(self._level[n])
            stack.append(self._lo[n])
            stack.append(self._hi[n])
        return frozenset(self._names[lv] for lv in levels)

    def pick(self, u: int) -> dict[str, bool] | None:
        """A satisfying partial assignment of ``u`` (``None`` if unsatisfiable).

        Prefers false values, so witnesses are small label sets.
        """
        if u == FALSE:
            return None
        assignment: dict[str, bool] = {}
        while u > TRUE:
            name = self._names[self._level[u]]
            if self._lo[u] != FALSE:
                assignment[name] = False
                u = self._lo[u]
            else:
                assignment[name] = True
                u = self._hi[u]
        return assignment

    def paths(self, u: int) -> Iterator[dict[str, bool]]:
        """Disjoint cubes (partial assignments) whose union is ``u``."""
        if u == FALSE:
            return
        if u == TRUE:
            yield {}
            return
        name = self._names[self._level[u]]
        for value, child in ((False, self._lo[u]), (True, self._hi[u])):
            for rest in self.paths(child):
                rest[name] = value
                yield rest

    def restrict(self, u: int, assignment: Mapping[str, bool]) -> int:
        """The cofactor of ``u`` for the given (partial) assignment."""
        by_level = {self._levels[n]: v for n, v in assignment.items() if n in self._levels}
        cache: dict[int, int] = {}

        def go(n: int) -> int:
            if n <= TRUE:
                return n
            r = cache.get(n)
            if r is not None:
                return r
            lv = self._level[n]
            if lv in by_level:
                r = go(self._hi[n] if by_level[lv] else self._lo[n])
            else:
                r = self._mk(lv, go(self._lo[n]), go(self._hi[n]))
            cache[n] = r
            return r

        return go(u)

    def compose(self, u: int, substitution: Mapping[str, int]) -> int:
        """Replaces variables by functions, all at once.

        Args:
            u: The function to rewrite.
            substitution: Variable name -> node to put in its place.
        """
        by_level = {self._levels[n]: g for n, g in substitution.items() if n in self._levels}
        cache: dict[int, int] = {}

        def go(n: int) -> int:
            if n <= TRUE:
                return n
            r = cache.get(n)
            if r is not None:
                return r
            lv = self._level[n]
            lo, hi = go(self._lo[n]), go(self._hi[n])
            g = by_level.get(lv)
            if g is None:
                g = self._mk(lv, FALSE, TRUE)
            r = self.ite(g, hi, lo)
            cache[n] = r
            return r

        return go(u)

    def exists(self, u: int, names: "set[str] | frozenset[str]") -> int:
        """Existential quantification of ``names`` out of ``u``."""
        levels = {self._levels[n] for n in names if n in self._levels}
        cache: dict[int, int] = {}

        def go(n: int) -> int:
            if n <= TRUE:
                return n
            r = cache.get(n)
            if r is not None:
                return r
            lv = self._level[n]
            lo, hi = go(self._lo[n]), go(self._hi[n])
            r = self.or_(lo, hi) if lv in levels else self._mk(lv, lo, hi)
            cache[n] = r
            return r

        return go(u)

    def translate(self, u: int, target: "BDD", rename: Mapping[str, str] | None = None) -> int:
        """Rebuilds ``u`` in another manager (optionally renaming variables)."""
        rename = rename or {}
        cache: dict[int, int] = {}

        def go(n: int) -> int:
            if n <= TRUE:
                return n
            r = cache.get(n)
            if r is not None:
                return r
            name = self._names[self._level[n]]
            v = target.var(rename.get(name, name))
            r = target.ite(v, go(self._hi[n]), go(self._lo[n]))
            cache[n] = r
            return r

        return go(u)

    def count(self, u: int, names: "tuple[str, ...] | list[str]") -> int:
        """Number of assignments to ``names`` (a superset of the support) satisfying ``u``."""
        levels = sorted(self._levels[n] for n in names)
        index = {lv: i for i, lv in enumerate(levels)}
        k = len(levels)
        cache: dict[int, int] = {}

        def pos(n: int) -> int:
            return k if n <= TRUE else index[self._level[n]]

        def go(n: int) -> int:
            # Counts assignments of the variables from pos(n) onwards.
            if n == FALSE:
                return 0
            if n == TRUE:
                return 1
            r = cache.get(n)
            if r is None:
                p = pos(n)
                lo, hi = self._lo[n], self._hi[n]
                r = go(lo) * (1 << (pos(lo) - p - 1)) + go(hi) * (1 << (pos(hi) - p - 1))
                cache[n] = r
            return r

        return go(u) * (1 << pos(u))
