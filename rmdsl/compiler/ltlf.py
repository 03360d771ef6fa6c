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
"""

from __future__ import annotations

from dataclasses import dataclass

from rmdsl.automaton.bdd import BDD, FALSE, TRUE
from rmdsl.automaton.guards import Guard, manager
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.automaton.minimize import minimize
from rmdsl.errors import InputLimitError, SourceError
from rmdsl.syntax import ast

#: A safety net against formulas whose automaton explodes.
MAX_DFA_STATES = 20000


# ----------------------------------------------------------- normal forms
@dataclass(frozen=True)
class _Lit:
    name: str
    positive: bool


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
        # Continuation-passing: the formula for `steps` followed by `cont`.
        if not steps:
            assert cont is not None
            return cont
        head, rest = steps[0], steps[1:]
        if isinstance(head, ast.Then):
            return seq(list(head.steps) + rest, cont)
        tail = seq(rest, cont) if rest or cont is not None else None
        if isinstance(head, ast.Either):
            return either(head, tail)
        if isinstance(head, ast.Forever):
            raise err(head, "forever(...) must be the last step of a top-level sequence")
        g = go(goal(head))
        return ast.Eventually(g if tail is None else ast.And(g, ast.Next(tail)))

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


def nnf(f: ast.Formula, negate: bool = False) -> object:
    """Negation normal form of a plain LTLf formula (after :func:`desugar`).

    Returns a tree of tuples: ``("lit", name, positive)``, ``("const", bool)``,
    and ``(op, args...)`` for ``and or X WX F G U R``. Tuples are hashable and
    compare structurally, which the construction relies on.
    """
    match f:
        case ast.Const(value=v):
            return ("const", v != negate)
        case ast.Prop(name=n):
            return ("lit", n, not negate)
        case ast.Not(arg=a):
            return nnf(a, not negate)
        case ast.And(left=a, right=b):
            return ("or" if negate else "and", nnf(a, negate), nnf(b, negate))
        case ast.Or(left=a, right=b):
            return ("and" if negate else "or", nnf(a, negate), nnf(b, negate))
        case ast.Implies(left=a, right=b):
            return ("and", nnf(a), nnf(b, True)) if negate else ("or", nnf(a, True), nnf(b))
        case ast.Iff(left=a, right=b):
            if negate:  # exactly one holds
                return ("or", ("and", nnf(a), nnf(b, True)), ("and", nnf(a, True), nnf(b)))
            return ("or", ("and", nnf(a), nnf(b)), ("and", nnf(a, True), nnf(b, True)))
        case ast.Next(arg=a):
            return ("WX" if negate else "X", nnf(a, negate))
        case ast.WeakNext(arg=a):
            return ("X" if negate else "WX", nnf(a, negate))
        case ast.Eventually(arg=a):
            return ("G" if negate else "F", nnf(a, negate))
        case ast.Always(arg=a):
            return ("F" if negate else "G", nnf(a, negate))
        case ast.Until(left=a, right=b):
            return ("R" if negate else "U", nnf(a, negate), nnf(b, negate))
        case ast.Release(left=a, right=b):
            return ("U" if negate else "R", nnf(a, negate), nnf(b, negate))
    raise TypeError(f"not a plain LTLf formula: {f!r}")


def propositions_of(f: ast.Formula) -> list[str]:
    """Propositions of ``f`` in order of first appearance."""
    return list(dict.fromkeys(p.name for p in ast.prop_nodes(f)))


# ------------------------------------------------------------ construction
class _Construction:
    """One run of the symbolic progression construction."""

    def __init__(self, propositions: list[str]) -> None:
        self.bdd = BDD()
        self.props = propositions
        for p in propositions:  # propositions above every atom in the order
            self.bdd.declare(p)
        self.num_props = len(propositions)
        self.atoms: dict[str, tuple[str, object]] = {}  # atom variable -> (kind, formula)
        self.atom_ids: dict[tuple[str, object], str] = {}
        self.prog_cache: dict[object, int] = {}

    def atom(self, kind: str, f: object) -> int:
        key = (kind, f)
        name = self.atom_ids.get(key)
        if name is None:
            name = f"@{len(self.atom_ids)}"
            self.atom_ids[key] = name
            self.atoms[name] = key
        return self.bdd.var(name)

    def prog(self, f: object) -> int:
        cached = self.prog_cache.get(f)
        if cached is not None:
            return cached
        b = self.bdd
        op = f[0]  # type: ignore[index]
        if op == "const":
            r = TRUE if f[1] else FALSE  # type: ignore[index]
        elif op == "lit":
            v = b.var(f[1])  # type: ignore[index]
            r = v if f[2] else b.not_(v)  # type: ignore[index]
        elif op == "and":
            r = b.and_(self.prog(f[1]), self.prog(f[2]))  # type: ignore[index]
        elif op == "or":
            r = b.or_(self.prog(f[1]), self.prog(f[2]))  # type: ignore[index]
        elif op in ("X", "WX"):
            r = self.atom(op, f[1])  # type: ignore[index]
        elif op == "F":
            r = b.or_(self.prog(f[1]), self.atom("X", f))  # type: ignore[index]
        elif op == "G":
            r = b.and_(self.prog(f[1]), self.atom("WX", f))  # type: ignore[index]
        elif op == "U":
            r = b.or_(self.prog(f[2]), b.and_(self.prog(f[1]), self.atom("X", f)))  # type: ignore[index]
        elif op == "R":
            r = b.and_(self.prog(f[2]), b.or_(self.prog(f[1]), self.atom("WX", f)))  # type: ignore[index]
        else:  # pragma: no cover - nnf() produces nothing else
            raise TypeError(op)
        self.prog_cache[f] = r
        return r

    def successors(self, state: int) -> dict[int, int]:
        """Maps each successor state to its guard (both nodes of ``self.bdd``)."""
        b = self.bdd
        subst = {name: self.prog(self.atoms[name][1]) for name in sorted(b.support(state))}
        combined = b.compose(state, subst)
        # Split the combined function at the frontier below the proposition levels.
        cache: dict[int, dict[int, int]] = {}

        def split(n: int) -> dict[int, int]:
            if n <= TRUE or b.level(n) >= self.num_props:
                return {n: TRUE}
            r = cache.get(n)
            if r is not None:
                return r
            var = b.var(b.name_at(b.level(n)))
            r = {}
            for child, lit in ((b.low(n), b.not_(var)), (b.high(n), var)):
                for succ, g in split(child).items():
                    r[succ] = b.or_(r.get(succ, FALSE), b.and_(lit, g))
            cache[n] = r
            return r

        return split(combined)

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
        InputLimitError: The automaton exceeds :data:`MAX_DFA_STATES`.
    """
    plain = desugar(formula, text=text, filename=filename)
    props = list(propositions) if propositions is not None else propositions_of(formula)
    for p in propositions_of(formula):
        if p not in props:
            props.append(p)
    dfa = build_dfa(nnf(plain), props)
    states, edges, accepting = dfa
    domain = Guard.true() if domain is None else domain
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


def build_dfa(formula: object, props: list[str]) -> tuple[list[int], list[tuple[int, int, Guard]], set[int]]:
    """The reachable DFA of an NNF formula, as (states, edges, accepting)."""
    c = _Construction(props)
    init = c.atom("X", formula)
    index = {init: 0}
    order = [init]
    edges: list[tuple[int, int, Guard]] = []
    i = 0
    m = manager()
    while i < len(order):
        s = order[i]
        for succ, guard in c.successors(s).items():
            if succ not in index:
                if len(index) >= MAX_DFA_STATES:
                    raise InputLimitError(
                        f"formula too complex: its automaton has more than {MAX_DFA_STATES} states"
                    )
                index[succ] = len(order)
                order.append(succ)
            edges.append((i, index[succ], Guard(c.bdd.translate(guard, m))))
        i += 1
    accepting = {index[s] for s in order if c.accepting(s)}
    return list(range(len(order))), edges, accepting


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
