"""LTLf to minimal DFA, by symbolic progression (formula derivatives).

The construction
----------------
A formula is first put in negation normal form (NNF). A DFA state is a Boolean
function over *obligation atoms* ``X psi`` (a next step exists and ``psi``
holds there) and ``WX psi`` (the trace ends, or ``psi`` holds at the next step),
kept as a BDD so equal functions are the same state. The initial state is the
single atom ``X phi``. Reading a step replaces each atom by the *progression*
of its argument, which is computed symbolically once per subformula::

    prog(p) = p                    prog(X a) = X a       prog(WX a) = WX a
    prog(a & b) = prog a & prog b  prog(a | b) = prog a | prog b
    prog(F a) = prog a | X F a     prog(G a) = prog a & WX G a
    prog(a U b) = prog b | (prog a & X(a U b))
    prog(a R b) = prog b & (prog a | WX(a R b))

The result is one BDD over the current step's propositions (ordered first) and
the next obligation atoms; the sub-BDDs reached once every proposition is
decided are the successor states, and the paths to them are the guards. A state
accepts (the trace may end) when it holds with every ``X`` atom false and every
``WX`` atom true. The reachable automaton is finally minimised by partition
refinement, so the result is the minimal DFA of the formula's language.

The domain (the valuations that can occur) is applied while progressing, not
only when minimising: the progression is conjoined with it at every step, so
successors reached only on impossible valuations are never built. Nested
thresholds ``F p0 & ... & F p31`` over one quantity thus take 33 states
instead of 2**32.

Budgets
-------
The minimal DFA of a short formula can be exponentially large. The
construction therefore has a budget, checked as it goes: at most
:data:`MAX_DFA_STATES` states, :data:`MAX_DFA_EDGES` edges and
:data:`MAX_BDD_NODES` BDD nodes. Exceeding one raises
:class:`~rmdsl.errors.InputLimitError` within a few seconds instead of running
for minutes. The budgets count work, not time, so a formula is accepted or
refused the same way on every machine.
"""

from __future__ import annotations


from rmdsl.automaton.bdd import BDD, FALSE, TRUE
from rmdsl.automaton.guards import Guard, manager
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.automaton.minimize import minimize
from rmdsl.errors import InputLimitError, SourceError
from rmdsl.syntax import ast

#: Budgets of one construction (see the module docstring).
MAX_DFA_STATES = 2000
MAX_DFA_EDGES = 20_000
MAX_BDD_NODES = 500_000


# ----------------------------------------------------------- normal forms
def desugar(f: ast.Formula, *, text: str | None = None, filename: str | None = None) -> ast.Formula:
    """Expands the sequencing forms (``then``, ``either``) into plain LTLf.

    ``g1 then g2 then ... gn`` is ``F(g1 & X F(g2 & ... X F gn))``: each goal
    is reached at some step and the next goal counts only from the step after.
    ``either(b1, ..., bn)`` commits to the branch whose first goal is reached
    first: branch ``i`` is ``(!g_1 & ... & !g_n without g_i) U (g_i & X rest_i)``,
    so goals reached at the same step keep all those branches alive.

    Raises:
        SourceError: ``forever`` below the top level, or a step that is not a
            propositional goal, ``either`` or a nested sequence.
    """

    def err(node: ast.Formula, msg: str, hint: str | None = None) -> SourceError:
        return SourceError(msg, text=text, filename=filename, span=node.span, hint=hint)

    def goal(node: ast.Formula) -> ast.Formula:
        if not is_propositional(node):
            raise err(
                node,
                "a step of `then`/`either` must be a propositional goal",
                "write the goal as a proposition or a Boolean combination; use LTLf operators outside the sequence",
            )
        return node

    def seq(steps: list[ast.Formula], cont: ast.Formula | None) -> ast.Formula:
        # Continuation-passing: the formula for `steps` followed by `cont`,
        # built from the last step back (a loop, not one frame per step). The
        # continuation is shared, not copied, by the branches of an either:
        # the result is a DAG that nnf() keeps shared.
        flat: list[ast.Formula] = []
        stack = list(reversed(steps))
        while stack:
            step = stack.pop()
            if isinstance(step, ast.Then):
                stack.extend(reversed(step.steps))
            else:
                flat.append(step)
        for step in flat:  # report the first bad step first
            if isinstance(step, ast.Forever):
                raise err(step, "forever(...) must be the last step of a top-level sequence")
            if isinstance(step, ast.Either):
                for b in step.branches:
                    branch_parts(b)
            else:
                goal(step)
        if not flat:
            assert cont is not None
            return cont
        tail = cont
        for head in reversed(flat):
            if isinstance(head, ast.Either):
                tail = either(head, tail)
            else:
                g = go(head)
                tail = ast.Eventually(g if tail is None else ast.And(g, ast.Next(tail)))
        assert tail is not None
        return tail

    def branch_parts(b: ast.Formula) -> tuple[ast.Formula, list[ast.Formula]]:
        steps = list(b.steps) if isinstance(b, ast.Then) else [b]
        first = steps[0]
        if isinstance(first, (ast.Either, ast.Then, ast.Forever)):
            raise err(first, "each branch of either(...) must start with a propositional goal")
        return go(goal(first)), steps[1:]

    def either(node: ast.Either, cont: ast.Formula | None) -> ast.Formula:
        parts = [branch_parts(b) for b in node.branches]
        options: list[ast.Formula] = []
        for i, (g, rest) in enumerate(parts):
            others = [ast.Not(h) for j, (h, _) in enumerate(parts) if j != i]
            guard: ast.Formula = others[0]
            for o in others[1:]:
                guard = ast.And(guard, o)
            tail = seq(rest, cont) if rest or cont is not None else None
            target = g if tail is None else ast.And(g, ast.Next(tail))
            options.append(ast.Until(guard, target))
        out = options[0]
        for o in options[1:]:
            out = ast.Or(out, o)
        return out

    def go(g: ast.Formula) -> ast.Formula:
        match g:
            case ast.Then(steps=steps):
                return seq(list(steps), None)
            case ast.Either():
                return either(g, None)
            case ast.Forever():
                raise err(g, "forever(...) may appear only at the top of a spec, or as the last step of its sequence")
            case ast.Const() | ast.Prop():
                return g
        if isinstance(g, ast.UNARY):
            return type(g)(go(g.arg))  # type: ignore[attr-defined]
        return type(g)(go(g.left), go(g.right))  # type: ignore[attr-defined]

    return go(f)


def is_propositional(f: ast.Formula) -> bool:
    """Whether ``f`` uses only ``! & | -> <->``, constants and propositions."""
    match f:
        case ast.Const() | ast.Prop():
            return True
        case ast.Not(arg=a):
            return is_propositional(a)
        case ast.And() | ast.Or() | ast.Implies() | ast.Iff():
            return is_propositional(f.left) and is_propositional(f.right)
    return False


class Nnf:
    """Formulas in negation normal form, hash-consed: each distinct node once.

    A node is an int indexing :attr:`nodes`; ``nodes[i]`` is ``("lit", name,
    positive)``, ``("const", bool)`` or ``(op, child, ...)`` for ``and or X WX
    F G U R`` with child ints. Equal subformulas are the same int, so a DAG
    (the continuation an ``either`` shares between its branches) stays a DAG:
    hashing or walking it never unfolds it into a tree.
    """

    def __init__(self) -> None:
        self.nodes: list[tuple] = []
        self._index: dict[tuple, int] = {}

    def make(self, node: tuple) -> int:
        i = self._index.get(node)
        if i is None:
            i = self._index[node] = len(self.nodes)
            self.nodes.append(node)
        return i


_DUAL = {"and": "or", "or": "and", "X": "WX", "WX": "X", "F": "G", "G": "F", "U": "R", "R": "U"}
_OPS = {
    ast.And: "and", ast.Or: "or", ast.Next: "X", ast.WeakNext: "WX",
    ast.Eventually: "F", ast.Always: "G", ast.Until: "U", ast.Release: "R",
}


def nnf(f: ast.Formula, table: Nnf | None = None) -> tuple[Nnf, int]:
    """Negation normal form of a plain LTLf formula (after :func:`desugar`).

    Returns:
        The table and the root node (see :class:`Nnf`). Subformulas shared in
        ``f`` (the same object) are converted once; the walk uses an explicit
        stack, so deep formulas need no recursion.
    """
    table = Nnf() if table is None else table
    memo: dict[tuple[int, bool], int] = {}
    keep: list[ast.Formula] = []  # keeps every visited node alive, so ids stay unique

    def parts(g: ast.Formula, neg: bool) -> list[tuple[ast.Formula, bool]]:
        """The (subformula, negated) pairs the NNF of (g, neg) is built from."""
        match g:
            case ast.Not(arg=a):
                return [(a, not neg)]
            case ast.Implies(left=a, right=b):
                return [(a, not neg), (b, neg)]
            case ast.Iff(left=a, right=b):
                return [(a, False), (b, False), (a, True), (b, True)]
        return [(c, neg) for c in ast.children(g)]

    def build(g: ast.Formula, neg: bool, kids: list[int]) -> int:
        match g:
            case ast.Const(value=v):
                return table.make(("const", v != neg))
            case ast.Prop(name=n):
                return table.make(("lit", n, not neg))
            case ast.Not():
                return kids[0]
            case ast.Implies():  # a -> b is !a | b; negated, a & !b (parts() negated the sides)
                a, b = kids
                return table.make(("and", a, b) if neg else ("or", a, b))
            case ast.Iff():
                a, b, na, nb = kids
                if neg:  # exactly one holds
                    return table.make(("or", table.make(("and", a, nb)), table.make(("and", na, b))))
                return table.make(("or", table.make(("and", a, b)), table.make(("and", na, nb))))
        op = _OPS.get(type(g))
        if op is None:
            raise TypeError(f"not a plain LTLf formula: {g!r}")
        return table.make((_DUAL[op] if neg else op, *kids))

    stack: list[tuple[ast.Formula, bool, bool]] = [(f, False, False)]
    while stack:
        g, neg, expanded = stack.pop()
        key = (id(g), neg)
        if key in memo:
            continue
        sub = parts(g, neg)
        if expanded:
            memo[key] = build(g, neg, [memo[(id(c), n)] for c, n in sub])
            continue
        keep.append(g)
        stack.append((g, neg, True))
        stack.extend((c, n) + (False,) for c, n in reversed(sub) if (id(c), n) not in memo)
    return table, memo[(id(f), False)]


def propositions_of(f: ast.Formula) -> list[str]:
    """Propositions of ``f`` in order of first appearance."""
    return list(dict.fromkeys(p.name for p in ast.prop_nodes(f)))


# ------------------------------------------------------------ construction
class _Construction:
    """One run of the symbolic progression construction over an :class:`Nnf` table."""

    def __init__(self, table: Nnf, propositions: list[str], domain: Guard | None = None) -> None:
        self.table = table
        self.bdd = BDD(max_nodes=MAX_BDD_NODES)
        self.props = propositions
        for p in propositions:  # propositions above every atom in the order
            self.bdd.declare(p)
        self.num_props = len(propositions)
        self.care = TRUE if domain is None else manager().translate(domain.node, self.bdd)
        self.atoms: dict[str, tuple[str, int]] = {}  # atom variable -> (kind, formula node)
        self.atom_ids: dict[tuple[str, int], str] = {}
        self.prog_cache: dict[int, tuple[int, bool]] = {}

    def atom(self, kind: str, f: int) -> int:
        key = (kind, f)
        name = self.atom_ids.get(key)
        if name is None:
            name = f"@{len(self.atom_ids)}"
            self.atom_ids[key] = name
            self.atoms[name] = key
        return self.bdd.var(name)

    def prog(self, f: int) -> int:
        """The progression of formula node ``f`` (see the module docstring), inside the domain."""
        nodes = self.table.nodes
        cache = self.prog_cache
        # Children first, with an explicit stack: formulas may be deep.
        stack = [(f, False)]
        while stack:
            g, expanded = stack.pop()
            if g in cache:
                continue
            node = nodes[g]
            kids = [c for c in node[1:] if isinstance(c, int) and not isinstance(c, bool)]
            if node[0] in ("const", "lit", "X", "WX"):
                kids = []
            elif node[0] in ("F", "G"):
                kids = kids[:1]
            if not expanded and any(k not in cache for k in kids):
                stack.append((g, True))
                # Left child on top: atoms are then made (and ordered in the
                # BDD) left to right, as the formula reads. The order matters:
                # F p0 & ... & F pn with atoms reversed costs n times more.
                stack.extend((k, False) for k in reversed(kids) if k not in cache)
                continue
            cache[g] = self._step(g, node)
        return cache[f][0]

    def _step(self, f: int, node: tuple) -> tuple[int, bool]:
        # (node, whether it already lies inside the domain). Only the domain's
        # valuations matter (successors() conjoins it anyway); cutting the
        # others keeps `F p0 & ... & F pn` over nested thresholds at about n
        # nodes instead of 2**n. Conjoining with the domain only where a
        # result can still stray outside saves most of those conjunctions.
        b = self.bdd
        cache = self.prog_cache
        op = node[0]
        inside = self.care == TRUE
        if op == "const":
            return (TRUE, inside) if node[1] else (FALSE, True)
        if op == "lit":
            v = b.var(node[1])
            return (v if node[2] else b.not_(v)), inside
        if op in ("X", "WX"):
            return self.atom(op, node[1]), inside
        if op in ("and", "or"):
            (x, xin), (y, yin) = cache[node[1]], cache[node[2]]
        elif op in ("F", "G"):
            (x, xin), (y, yin) = cache[node[1]], (self.atom("X" if op == "F" else "WX", f), inside)
        elif op in ("U", "R"):
            (x, xin), (y, yin) = cache[node[2]], cache[node[1]]
            a = self.atom("X" if op == "U" else "WX", f)
            y, yin = (b.and_(y, a), yin) if op == "U" else (b.or_(y, a), yin and inside)
        else:  # pragma: no cover - nnf() produces nothing else
            raise TypeError(op)
        if op in ("and", "G", "R"):
            r, inside = b.and_(x, y), xin or yin
        else:  # or, F, U
            r, inside = b.or_(x, y), xin and yin
        if not inside:
            r, inside = b.and_(r, self.care), True
        return r, inside

    def successors(self, state: int) -> dict[int, int]:
        """Maps each successor state to its guard (both nodes of ``self.bdd``)."""
        b = self.bdd
        subst = {name: self.prog(self.atoms[name][1]) for name in sorted(b.support(state))}
        combined = b.compose(state, subst, within=self.care)
        # Split the combined function at the frontier below the proposition
        # levels: node -> {frontier node: guard of the paths from node to it},
        # children before parents (no recursion: one frame per proposition).
        # A guard from a child tests only variables below the node, so joining
        # the two children's guards is a single node, never an ite.
        split: dict[int, dict[int, int]] = {}
        limit = self.num_props

        def part(n: int) -> dict[int, int]:
            if n <= TRUE or b.level(n) >= limit:
                return {n: TRUE}
            return split[n]

        for n in b.postorder_above(combined, limit):
            level = b.level(n)
            low, high = part(b.low(n)), part(b.high(n))
            split[n] = {
                succ: b.node(level, low.get(succ, FALSE), high.get(succ, FALSE)) for succ in {**low, **high}
            }
        out = part(combined)
        # Every path to a state lies inside the domain (combined does); paths
        # to the false leaf may also be impossible valuations: only the
        # possible ones make the edge to the rejecting sink.
        if FALSE in out:
            out[FALSE] = b.and_(out[FALSE], self.care)
            if out[FALSE] == FALSE:
                del out[FALSE]
        return out

    def accepting(self, state: int) -> bool:
        b = self.bdd
        assignment = {name: kind == "WX" for name, (kind, _) in self.atoms.items()}
        return b.restrict(state, assignment) == TRUE


def compile_ltlf(
    formula: ast.Formula,
    propositions: list[str] | None = None,
    *,
    domain: Guard | None = None,
    reward: float = 1.0,
    name: str | None = None,
    text: str | None = None,
    filename: str | None = None,
) -> RewardMachine:
    """Compiles an LTLf formula (sequencing forms allowed) to its minimal DFA.

    The DFA is returned as a reward machine: ``accepting`` holds the states
    where the trace read so far satisfies the formula; the transitions that
    enter an accepting state from a non-accepting one pay ``reward``; the
    accepting and rejecting sinks (states whose verdict can no longer change)
    are terminal.

    Args:
        formula: The formula (AST).
        propositions: The machine's propositions in order (default: those of
            the formula in order of appearance); must include the formula's.
        domain: The valuations that can occur (default: all).
        reward: Reward on becoming accepting.
        name: Machine name.
        text: Source text, for error messages.
        filename: Source file name, for error messages.

    Raises:
        SourceError: Misplaced ``forever`` or non-propositional sequence steps.
        InputLimitError: The construction exceeds its budget (see the module
            docstring).
    """
    plain = desugar(formula, text=text, filename=filename)
    props = list(propositions) if propositions is not None else propositions_of(formula)
    for p in propositions_of(formula):
        if p not in props:
            props.append(p)
    domain = Guard.true() if domain is None else domain
    table, root = nnf(plain)
    dfa = build_dfa(table, root, props, domain)
    states, edges, accepting = dfa
    # A machine with the raw DFA (no terminals yet), minimised for acceptance.
    raw = RewardMachine(
        propositions=tuple(props),
        num_states=len(states),
        initial=0,
        edges=tuple(Edge(u, v, g, Reward()) for u, v, g in edges),
        accepting=frozenset(accepting),
        domain=domain,
        name=name,
    )
    minimal = minimize(raw)
    return _with_rewards_and_sinks(minimal, reward)


def build_dfa(
    table: Nnf, formula: int, props: list[str], domain: Guard | None = None
) -> tuple[list[int], list[tuple[int, int, Guard]], set[int]]:
    """The reachable DFA of an NNF formula over the valuations of ``domain``, as (states, edges, accepting).

    Raises:
        InputLimitError: The construction exceeds its budget.
    """
    c = _Construction(table, props, domain)
    init = c.atom("X", formula)
    index = {init: 0}
    order = [init]
    edges: list[tuple[int, int, Guard]] = []
    i = 0
    m = manager()
    memo: dict[int, int] = {}  # guards share most of their nodes
    while i < len(order):
        s = order[i]
        try:
            successors = c.successors(s)
        except InputLimitError as exc:  # the BDD's node budget
            raise _too_complex(str(exc)) from None
        for succ, guard in successors.items():
            if succ not in index:
                if len(index) >= MAX_DFA_STATES:
                    raise _too_complex(f"more than {MAX_DFA_STATES} states")
                index[succ] = len(order)
                order.append(succ)
            edges.append((i, index[succ], Guard(c.bdd.translate(guard, m, memo=memo))))
            if len(edges) > MAX_DFA_EDGES:
                raise _too_complex(f"more than {MAX_DFA_EDGES} edges")
        i += 1
    accepting = {index[s] for s in order if c.accepting(s)}
    return list(range(len(order))), edges, accepting


def _too_complex(what: str) -> InputLimitError:
    return InputLimitError(f"the formula's automaton is too large to build: {what} (the construction's budget)")


def _with_rewards_and_sinks(m: RewardMachine, reward: float) -> RewardMachine:
    """Marks verdict sinks terminal and pays ``reward`` on becoming accepting."""
    sinks = set()
    for u in m.states:
        out = m.out_edges(u)
        if all(e.target == u for e in out):
            sinks.add(u)
    edges = []
    for e in m.edges:
        if e.source in sinks:
            continue
        r = Reward.of(reward) if (e.target in m.accepting and e.source not in m.accepting) else Reward()
        edges.append(Edge(e.source, e.target, e.guard, r))
    return m.with_changes(edges=tuple(edges), terminal=frozenset(sinks))
