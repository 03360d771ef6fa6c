"""A small reduced ordered binary decision diagram (ROBDD) package.

Guards of reward machines, domain constraints and the states of the LTLf
construction are Boolean functions; BDDs make them canonical (equal functions
are the same node), so equality tests, emptiness checks and witnesses are cheap
and exact. Nodes are plain integers owned by a :class:`BDD` manager; ``0`` is
false and ``1`` is true.

Every algorithm here walks the diagram with an explicit stack, never by
recursion: a path through a BDD visits one node per variable, and a task may
well have more variables than Python's recursion limit allows frames.

Size: one module of about 550 lines on purpose: the node table, the
memoised operations and the iterative traversals share the table's
invariants (hash-consing, variable order), which a split would expose.
"""

from __future__ import annotations

from collections.abc import Container, Iterator, Mapping

from rmdsl.errors import InputLimitError

FALSE = 0
TRUE = 1
_TERMINAL_LEVEL = 1 << 30


class BDD:
    """A BDD manager: a variable order plus a table of unique nodes.

    Variables are ordered by the time they are first declared. Nodes from one
    manager must never be mixed with nodes of another.

    Args:
        max_nodes: A budget: creating more nodes than this raises
            :class:`~rmdsl.errors.InputLimitError` (``None``: no limit). Used by
            constructions that a small input can make explode.
    """

    def __init__(self, max_nodes: int | None = None) -> None:
        self.max_nodes = max_nodes
        self._names: list[str] = []
        self._levels: dict[str, int] = {}
        # Node id -> (level, low child, high child); 0 and 1 are the terminals.
        self._level: list[int] = [_TERMINAL_LEVEL, _TERMINAL_LEVEL]
        self._lo: list[int] = [0, 1]
        self._hi: list[int] = [0, 1]
        self._unique: dict[tuple[int, int, int], int] = {}
        self._ite_cache: dict[tuple[int, int, int], int] = {}
        self._apply_cache: dict[tuple[int, int, int], int] = {}
        self._support_cache: dict[int, frozenset[str]] = {}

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
            if self.max_nodes is not None and u >= self.max_nodes:
                raise InputLimitError(f"more than {self.max_nodes} BDD nodes")
            self._level.append(level)
            self._lo.append(lo)
            self._hi.append(hi)
            self._unique[key] = u
        return u

    def node(self, level: int, low: int, high: int) -> int:
        """The node testing the variable at ``level`` (both children must test only deeper levels)."""
        return self._mk(level, low, high)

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
        cache = self._ite_cache
        cached = cache.get((f, g, h))
        if cached is not None:
            return cached
        lv, lo, hi, mk = self._level, self._lo, self._hi, self._mk
        # Shannon expansion on the top variable, depth first: a triple on the
        # stack asks for ite of it; an int marks where the two cofactors of the
        # triple just below it are complete on `done` (low first, then high).
        todo: list = [(f, g, h)]
        done: list[int] = []
        while todo:
            item = todo.pop()
            if item.__class__ is int:
                high = done.pop()
                low = done.pop()
                key = todo.pop()
                r = mk(item, low, high)
                cache[key] = r
                done.append(r)
                continue
            f, g, h = item
            if f == TRUE:
                done.append(g)
                continue
            if f == FALSE or g == h:
                done.append(h)
                continue
            if g == TRUE and h == FALSE:
                done.append(f)
                continue
            r = cache.get(item)
            if r is not None:
                done.append(r)
                continue
            top = min(lv[f], lv[g], lv[h])
            f0, f1 = (lo[f], hi[f]) if lv[f] == top else (f, f)
            g0, g1 = (lo[g], hi[g]) if lv[g] == top else (g, g)
            h0, h1 = (lo[h], hi[h]) if lv[h] == top else (h, h)
            todo.append(item)
            todo.append(top)
            todo.append((f1, g1, h1))
            todo.append((f0, g0, h0))
        return done[0]

    def not_(self, f: int) -> int:
        """Negation."""
        return self.ite(f, FALSE, TRUE)

    def and_(self, f: int, g: int) -> int:
        """Conjunction."""
        return self._apply(f, g, FALSE)

    def or_(self, f: int, g: int) -> int:
        """Disjunction."""
        return self._apply(f, g, TRUE)

    def _apply(self, f: int, g: int, zero: int) -> int:
        """``f & g`` (``zero`` false) or ``f | g`` (``zero`` true): ite with two
        operands, cheaper in the hot loops of the LTLf construction.

        ``zero`` is the absorbing value; the other terminal is the neutral one.
        """
        one = TRUE - zero
        if f == zero or g == zero:
            return zero
        if f == one or f == g:
            return g
        if g == one:
            return f
        cache = self._apply_cache
        key = (f, g, zero) if f < g else (g, f, zero)
        cached = cache.get(key)
        if cached is not None:
            return cached
        lv, lo, hi, mk = self._level, self._lo, self._hi, self._mk
        todo: list = [key]  # as in ite(): triples to do, ints mark completed cofactors
        done: list[int] = []
        while todo:
            item = todo.pop()
            if item.__class__ is int:
                high = done.pop()
                low = done.pop()
                r = mk(item, low, high)
                cache[todo.pop()] = r
                done.append(r)
                continue
            f, g, _ = item
            if f == zero or g == zero:
                done.append(zero)
                continue
            if f == one or f == g:
                done.append(g)
                continue
            if g == one:
                done.append(f)
                continue
            r = cache.get(item)
            if r is not None:
                done.append(r)
                continue
            lf, lg = lv[f], lv[g]
            if lf == lg:
                top, f0, f1, g0, g1 = lf, lo[f], hi[f], lo[g], hi[g]
            elif lf < lg:
                top, f0, f1, g0, g1 = lf, lo[f], hi[f], g, g
            else:
                top, f0, f1, g0, g1 = lg, f, f, lo[g], hi[g]
            todo.append(item)
            todo.append(top)
            todo.append((f1, g1, zero) if f1 < g1 else (g1, f1, zero))
            todo.append((f0, g0, zero) if f0 < g0 else (g0, f0, zero))
        return done[0]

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

    def valuations(self, names: "list[str] | tuple[str, ...]", rows: "list[list[bool]]") -> int:
        """The function that holds exactly on the given assignments of ``names``.

        Args:
            names: Variables (declared here if new).
            rows: Assignments, one bool per name; repeats are fine. Variables
                other than ``names`` are left free.
        """
        if not rows:
            return FALSE
        levels = [self.declare(n) for n in names]
        order = sorted(range(len(names)), key=levels.__getitem__)
        # Each row as the binary number of its values in level order; the
        # node of a prefix is built from the nodes of its two extensions,
        # deepest level first, so the cost is rows x names (no recursion).
        codes = set()
        for row in rows:
            code = 1  # a leading 1 keeps prefixes of different lengths apart
            for i in order:
                code = code << 1 | bool(row[i])
            codes.add(code)
        nodes = dict.fromkeys(codes, TRUE)
        for i in reversed(order):
            parents: dict[int, list[int]] = {}
            for code, node in nodes.items():
                parents.setdefault(code >> 1, [FALSE, FALSE])[code & 1] = node
            nodes = {code: self._mk(levels[i], lo, hi) for code, (lo, hi) in parents.items()}
        return nodes[1]

    # -- queries ----------------------------------------------------------
    def evaluate(self, u: int, true_vars: "set[str] | frozenset[str]") -> bool:
        """Evaluates ``u`` where exactly the variables in ``true_vars`` hold."""
        names = self._names
        while u > TRUE:
            u = self._hi[u] if names[self._level[u]] in true_vars else self._lo[u]
        return u == TRUE

    def support(self, u: int) -> frozenset[str]:
        """The variables ``u`` depends on."""
        # Nodes never change, so their supports can be kept (machines check
        # the support of every guard, often of the same nodes).
        cached = self._support_cache.get(u)
        if cached is not None:
            return cached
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
        result = frozenset(self._names[lv] for lv in levels)
        self._support_cache[u] = result
        return result

    def isop(self, lower: int, upper: int) -> list[dict[str, bool]]:
        """An irredundant sum of products between ``lower`` and ``upper`` (Minato-Morreale).

        Every cube implies ``upper`` and together they cover ``lower``; none
        can be left out. The result depends on the variable order only, and
        costs about the product of the two diagrams' sizes, never a walk over
        all their paths. ``lower`` must imply ``upper``.
        """
        level, lo, hi = self._level, self._lo, self._hi
        memo: dict[tuple[int, int], tuple[tuple[tuple[tuple[int, bool], ...], ...], int]] = {}
        # Frames [stage, L, U, x, L0, L1, U0, U1, A, B]; `result` carries the
        # (cubes, function) of the frame that just finished to its parent.
        stack: list[list] = [[0, lower, upper]]
        result: tuple = ((), FALSE)
        while stack:
            frame = stack[-1]
            stage = frame[0]
            if stage == 0:
                L, U = frame[1], frame[2]
                if L == FALSE:
                    result = ((), FALSE)
                    stack.pop()
                    continue
                if U == TRUE:
                    result = (((),), TRUE)
                    stack.pop()
                    continue
                cached = memo.get((L, U))
                if cached is not None:
                    result = cached
                    stack.pop()
                    continue
                x = min(level[L], level[U])
                L0, L1 = (lo[L], hi[L]) if level[L] == x else (L, L)
                U0, U1 = (lo[U], hi[U]) if level[U] == x else (U, U)
                frame[0:] = [1, L, U, x, L0, L1, U0, U1, None, None]
                stack.append([0, self.and_(L0, self.not_(U1)), U0])
            elif stage == 1:
                frame[8] = result
                frame[0] = 2
                stack.append([0, self.and_(frame[5], self.not_(frame[6])), frame[7]])
            elif stage == 2:
                frame[9] = result
                frame[0] = 3
                (_, fa), (_, fb) = frame[8], result
                rest = self.or_(self.and_(frame[4], self.not_(fa)), self.and_(frame[5], self.not_(fb)))
                stack.append([0, rest, self.and_(frame[6], frame[7])])
            else:
                (ca, fa), (cb, fb), (cc, fc) = frame[8], frame[9], result
                x = frame[3]
                cubes = tuple(((x, False),) + c for c in ca) + tuple(((x, True),) + c for c in cb) + cc
                result = (cubes, self.or_(self._mk(x, fa, fb), fc))
                memo[(frame[1], frame[2])] = result
                stack.pop()
        names = self._names
        return [{names[lv]: v for lv, v in cube} for cube in result[0]]

    def intersects_cube(self, u: int, cube: Mapping[str, bool]) -> bool:
        """Whether ``u`` holds somewhere in the cube (a partial assignment); reads only."""
        by_level = {self._levels[n]: v for n, v in cube.items() if n in self._levels}
        level, lo, hi = self._level, self._lo, self._hi
        seen: set[int] = set()
        stack = [u]
        while stack:
            n = stack.pop()
            if n == TRUE:
                return True
            if n == FALSE or n in seen:
                continue
            seen.add(n)
            value = by_level.get(level[n])
            if value is None:
                stack.append(lo[n])
                stack.append(hi[n])
            else:
                stack.append(hi[n] if value else lo[n])
        return False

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
        """Disjoint cubes (partial assignments) whose union is ``u``, low branches first."""
        names, level, lo, hi = self._names, self._level, self._lo, self._hi
        stack: list[tuple[int, dict[str, bool]]] = [(u, {})]
        while stack:
            n, cube = stack.pop()
            if n == FALSE:
                continue
            if n == TRUE:
                yield cube
                continue
            name = names[level[n]]
            stack.append((hi[n], {**cube, name: True}))
            stack.append((lo[n], {**cube, name: False}))

    def postorder(self, u: int) -> list[int]:
        """The inner nodes reachable from ``u``, each after both of its children."""
        return self.postorder_above(u, _TERMINAL_LEVEL)

    def postorder_above(self, u: int, limit: int, known: "Container[int]" = ()) -> list[int]:
        """The inner nodes reachable from ``u`` through nodes of level < ``limit``, children first.

        Nodes in ``known`` are left out, and so is what lies below them only.
        """
        level, lo, hi = self._level, self._lo, self._hi
        order: list[int] = []
        seen: set[int] = set()
        stack: list[tuple[int, bool]] = [(u, False)]
        while stack:
            n, expanded = stack.pop()
            if n <= TRUE or n in seen or level[n] >= limit or n in known:
                continue
            if expanded:
                seen.add(n)
                order.append(n)
                continue
            stack.append((n, True))
            stack.append((hi[n], False))
            stack.append((lo[n], False))
        return order

    def restrict(self, u: int, assignment: Mapping[str, bool]) -> int:
        """The cofactor of ``u`` for the given (partial) assignment."""
        by_level = {self._levels[n]: v for n, v in assignment.items() if n in self._levels}
        level, lo, hi = self._level, self._lo, self._hi
        res = {FALSE: FALSE, TRUE: TRUE}
        for n in self.postorder(u):
            lv = level[n]
            if lv in by_level:
                res[n] = res[hi[n] if by_level[lv] else lo[n]]
            else:
                res[n] = self._mk(lv, res[lo[n]], res[hi[n]])
        return res[u]

    def compose(self, u: int, substitution: Mapping[str, int], within: int = TRUE) -> int:
        """Replaces variables by functions, all at once.

        Args:
            u: The function to rewrite.
            substitution: Variable name -> node to put in its place.
            within: The result is conjoined with this function, and so is
                every intermediate result: where ``within`` rules out most
                assignments, the intermediate diagrams stay as small as the
                result (the LTLf construction passes the domain).
        """
        by_level = {self._levels[n]: g for n, g in substitution.items() if n in self._levels}
        level, lo, hi = self._level, self._lo, self._hi
        # ite(g, hi & w, lo & w) == ite(g, hi, lo) & w: seeding the true leaf
        # with `within` conjoins every partial result.
        res = {FALSE: FALSE, TRUE: within}
        for n in self.postorder(u):
            lv = level[n]
            g = by_level.get(lv)
            if g is None:
                g = self._mk(lv, FALSE, TRUE)
            high, low = res[hi[n]], res[lo[n]]
            # Conjunctions of obligations (low is false) are the common case;
            # the two-operand apply is cheaper than a three-operand ite.
            res[n] = self.and_(g, high) if low == FALSE else self.ite(g, high, low)
        return res[u]

    def exists(self, u: int, names: "set[str] | frozenset[str]") -> int:
        """Existential quantification of ``names`` out of ``u``."""
        levels = {self._levels[n] for n in names if n in self._levels}
        level, lo, hi = self._level, self._lo, self._hi
        res = {FALSE: FALSE, TRUE: TRUE}
        for n in self.postorder(u):
            lv = level[n]
            a, b = res[lo[n]], res[hi[n]]
            res[n] = self.or_(a, b) if lv in levels else self._mk(lv, a, b)
        return res[u]

    def translate(
        self, u: int, target: "BDD", rename: Mapping[str, str] | None = None, memo: dict[int, int] | None = None
    ) -> int:
        """Rebuilds ``u`` in another manager (optionally renaming variables).

        Args:
            u: The node to rebuild.
            target: The manager to rebuild it in.
            rename: Variable name here -> name there.
            memo: Node here -> node there, kept by a caller that translates
                many functions sharing nodes (same ``target`` and ``rename``).
        """
        rename = rename or {}
        names, level, lo, hi = self._names, self._level, self._lo, self._hi
        res = {FALSE: FALSE, TRUE: TRUE} if memo is None else memo
        res.setdefault(FALSE, FALSE)
        res.setdefault(TRUE, TRUE)
        for n in self.postorder_above(u, _TERMINAL_LEVEL, res):
            name = names[level[n]]
            v = target.var(rename.get(name, name))
            res[n] = target.ite(v, res[hi[n]], res[lo[n]])
        return res[u]

    def count(self, u: int, names: "tuple[str, ...] | list[str]") -> int:
        """Number of assignments to ``names`` (a superset of the support) satisfying ``u``."""
        levels = sorted(self._levels[n] for n in names)
        index = {lv: i for i, lv in enumerate(levels)}
        k = len(levels)
        level, lo, hi = self._level, self._lo, self._hi

        def pos(n: int) -> int:
            return k if n <= TRUE else index[level[n]]

        # Assignments of the variables from pos(n) onwards that satisfy n.
        res = {FALSE: 0, TRUE: 1}
        for n in self.postorder(u):
            p = pos(n)
            a, b = lo[n], hi[n]
            res[n] = res[a] * (1 << (pos(a) - p - 1)) + res[b] * (1 << (pos(b) - p - 1))
        return res[u] * (1 << pos(u))
