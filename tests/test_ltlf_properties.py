"""Property tests of the LTLf compiler, minimisation, equivalence, guards and tables.

The oracle is :mod:`ltlf_reference`, an evaluator written from the LTLf
semantics (and the definitions of ``then``/``either``), independent of
``desugar`` and of the automaton construction.
"""

from __future__ import annotations

import functools
import itertools
import os
import random
import sys
from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, os.path.dirname(__file__))

import ltlf_reference as ref  # noqa: E402
import strategies as S  # noqa: E402

import rmdsl  # noqa: E402
from rmdsl.automaton.bdd import BDD, FALSE, TRUE  # noqa: E402
from rmdsl.automaton.guards import Guard  # noqa: E402
from rmdsl.automaton.machine import Edge, RewardMachine  # noqa: E402
from rmdsl.compiler.guards import guard_from_ast  # noqa: E402
from rmdsl.syntax import ast, parse_formula, parse_guard, to_text  # noqa: E402

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

#: Domain constraints used with random formulas, and the valuations they allow.
DOMAINS = ("!(a & b)", "!(a & b) & !(a & c) & !(b & c)", "a | b | c", "a -> b", "!c")


@functools.lru_cache(maxsize=4096)
def compiled(text: str, domain: str | None = None) -> RewardMachine:
    return rmdsl.compile_formula(text, domain=domain)


def allowed_valuations(domain: str | None, alphabet=S.ALPHABET) -> list[frozenset[str]]:
    vals = S.all_valuations(alphabet)
    if domain is None:
        return vals
    f = parse_guard(domain)
    return [v for v in vals if ref.eval_prop(f, v)]


def short_traces(max_len: int, valuations) -> list[list[frozenset[str]]]:
    return list(S.all_traces(max_len, valuations=valuations))


ALL_SHORT = short_traces(2, S.all_valuations())


def check_against_reference(f: ast.Formula, traces, domain: str | None = None) -> None:
    text = to_text(f)
    m = compiled(text, domain)
    for t in traces:
        expected = ref.satisfies(f, t)
        assert m.accepts(t) == expected, f"{text!r} (domain {domain!r}) on {[sorted(s) for s in t]}: expected {expected}"


# ------------------------------------------------------ (a) plain LTLf
@settings(max_examples=250, **SETTINGS)
@given(f=S.ltl(3), extra=st.lists(S.traces(), min_size=10, max_size=10))
def test_compiled_formula_matches_reference(f, extra):
    check_against_reference(f, ALL_SHORT + extra)


@settings(max_examples=100, **SETTINGS)
@given(f=st.one_of(S.ltl(4), S.rich()), extra=st.lists(S.traces(max_size=6), min_size=20, max_size=20))
def test_deeper_formulas_match_reference(f, extra):
    check_against_reference(f, extra)


# ------------------------------------------------------ (b) sequencing forms
@settings(max_examples=200, **SETTINGS)
@given(f=S.sequencing(2), extra=st.lists(S.traces(), min_size=15, max_size=15))
def test_sequencing_matches_reference(f, extra):
    check_against_reference(f, ALL_SHORT + extra)


@settings(max_examples=120, **SETTINGS)
@given(f=st.one_of(S.sequencing(2), S.ltl(3)), domain=st.sampled_from(DOMAINS), data=st.data())
def test_matches_reference_under_domain(f, domain, data):
    vals = allowed_valuations(domain)
    traces = short_traces(2, vals) + data.draw(
        st.lists(S.traces(valuations=vals), min_size=15, max_size=15), label="traces"
    )
    check_against_reference(f, traces, domain)
    # Valuations outside the domain are refused, not silently read.
    m = compiled(to_text(f), domain)
    for v in S.all_valuations():
        if v not in vals:
            with pytest.raises(ValueError):
                m.accepts([v])


# ---------------------------------------------------------- (c) minimisation
def _traces_agree(m1: RewardMachine, m2: RewardMachine, traces) -> None:
    for t in traces:
        assert m1.accepts(t) == m2.accepts(t)
        s1, s2 = m1.initial, m2.initial
        for x in t:
            s1, r1 = m1.step(s1, x)
            s2, r2 = m2.step(s2, x)
            assert r1 == r2
            assert (s1 in m1.terminal) == (s2 in m2.terminal)


@settings(max_examples=120, **SETTINGS)
@given(
    f=st.one_of(S.ltl(3), S.sequencing(2), S.rich()),
    domain=st.one_of(st.none(), st.sampled_from(DOMAINS)),
    data=st.data(),
)
def test_minimize_is_idempotent_and_preserves_language(f, domain, data):
    m = compiled(to_text(f), domain)
    mm = rmdsl.minimize(m)
    assert mm.to_dict() == m.to_dict()
    assert rmdsl.equivalent(mm, m)
    vals = allowed_valuations(domain)
    traces = data.draw(st.lists(S.traces(valuations=vals), min_size=20, max_size=20), label="traces")
    _traces_agree(m, mm, traces)
    # Ignoring acceptance may merge more, but never changes rewards/terminations.
    loose = rmdsl.minimize(m, respect_acceptance=False)
    assert loose.num_states <= m.num_states
    assert rmdsl.equivalent(loose, m)


def blow_up(m: RewardMachine, rnd: random.Random, junk: int = 2) -> RewardMachine:
    """An equivalent, non-minimal machine: two copies of every state, edges
    split at random between the copies, states shuffled, plus unreachable junk."""
    n = m.num_states
    total = 2 * n + junk
    perm = list(range(total))
    rnd.shuffle(perm)

    def sid(u: int, c: int) -> int:
        return perm[u + c * n]

    edges = []
    for c in (0, 1):
        for e in m.edges:
            if m.propositions:
                p = Guard.var(rnd.choice(m.propositions))
                first = rnd.choice((0, 1))
                edges.append(Edge(sid(e.source, c), sid(e.target, first), e.guard & p, e.reward))
                edges.append(Edge(sid(e.source, c), sid(e.target, 1 - first), e.guard & ~p, e.reward))
            else:
                edges.append(Edge(sid(e.source, c), sid(e.target, rnd.choice((0, 1))), e.guard, e.reward))
    for j in range(junk):  # unreachable states (self loops, one pays a reward)
        edges.append(Edge(perm[2 * n + j], perm[2 * n + j], Guard.true(), rmdsl.Reward.of(j + 5.0)))
    return RewardMachine(
        propositions=m.propositions,
        num_states=total,
        initial=sid(m.initial, rnd.choice((0, 1))),
        edges=tuple(edges),
        terminal=frozenset(sid(u, c) for u in m.terminal for c in (0, 1)),
        accepting=frozenset(sid(u, c) for u in m.accepting for c in (0, 1)),
        domain=m.domain,
        name=m.name,
    )


@settings(max_examples=100, **SETTINGS)
@given(
    f=st.one_of(S.ltl(3), S.sequencing(2), S.rich()),
    domain=st.one_of(st.none(), st.sampled_from(DOMAINS)),
    seed=st.integers(0, 2**32 - 1),
    data=st.data(),
)
def test_minimize_shrinks_blown_up_machines(f, domain, seed, data):
    m = compiled(to_text(f), domain)
    big = blow_up(m, random.Random(seed))
    assert rmdsl.equivalent(big, m)
    small = rmdsl.minimize(big)
    assert small.num_states == m.num_states
    assert rmdsl.equivalent(small, m)
    # Canonical numbering: the result does not depend on how states were numbered.
    assert small.to_dict() == m.to_dict()
    vals = allowed_valuations(domain)
    traces = data.draw(st.lists(S.traces(valuations=vals), min_size=20, max_size=20), label="traces")
    _traces_agree(big, m, traces)
    _traces_agree(small, m, traces)


# ------------------------------------------------------------ (d) minimality
def _delta(m: RewardMachine, vals):
    return {(u, v): m.transition(u, v)[0] for u in m.states for v in vals}


def _accept_signature(m: RewardMachine, delta, vals, u: int, max_len: int) -> frozenset:
    """The suffixes of length 0..max_len accepted from ``u`` (brute force)."""
    out = set()
    for k in range(max_len + 1):
        for w in itertools.product(vals, repeat=k):
            s = u
            for x in w:
                s = delta[(s, x)]
            if s in m.accepting:
                out.add(w)
    return frozenset(out)


def _acceptance_distinguishable(m: RewardMachine, delta, vals, u: int, v: int) -> bool:
    """Exact: some suffix (possibly empty) is accepted from exactly one of ``u``, ``v``."""
    seen = {(u, v)}
    queue = deque([(u, v)])
    while queue:
        p, q = queue.popleft()
        if (p in m.accepting) != (q in m.accepting):
            return True
        for x in vals:
            nxt = (delta[(p, x)], delta[(q, x)])
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return False


def _simulate(m: RewardMachine, start: int, trace):
    """Per step: (reward, terminated after the step)."""
    s = start
    out = []
    for x in trace:
        s, r = m.transition(s, x)
        out.append((r, s in m.terminal))
    return out


@settings(max_examples=80, **SETTINGS)
@given(f=st.one_of(S.ltl(3), S.sequencing(2), S.rich()), domain=st.one_of(st.none(), st.none(), st.sampled_from(DOMAINS)))
def test_compiled_machines_are_minimal(f, domain):
    m = compiled(to_text(f), domain)
    vals = [v & frozenset(m.propositions) for v in allowed_valuations(domain)]
    vals = sorted(set(vals), key=sorted)
    delta = _delta(m, vals)
    brute = m.num_states <= 6  # then suffixes of length <= n - 2 <= 4 suffice
    sigs = {u: _accept_signature(m, delta, vals, u, 4) for u in m.states} if brute else {}
    for u, v in itertools.combinations(m.states, 2):
        assert _acceptance_distinguishable(m, delta, vals, u, v), f"{to_text(f)!r}: states {u}, {v} equivalent"
        if brute:
            assert sigs[u] != sigs[v], f"{to_text(f)!r}: states {u}, {v} not distinguished by suffixes <= 4"
        d = rmdsl.find_difference(m.with_changes(initial=u), m.with_changes(initial=v))
        if d is not None:  # a reported difference must be real
            a, b = _simulate(m, u, d.trace), _simulate(m, v, d.trace)
            if d.trace:
                assert a[:-1] == b[:-1] and a[-1] != b[-1]
                assert (a[-1][0], b[-1][0]) == d.rewards
                assert (a[-1][1], b[-1][1]) == d.terminated
            else:
                assert (u in m.terminal) != (v in m.terminal)


# ------------------------------------------------------- (e) print -> parse
@settings(max_examples=400, **SETTINGS)
@given(f=S.any_formula(4))
def test_print_parse_round_trip(f):
    text = to_text(f)
    assert parse_formula(text) == f, text


@settings(max_examples=100, **SETTINGS)
@given(f=S.any_formula(3))
def test_printing_is_stable(f):
    text = to_text(f)
    assert to_text(parse_formula(text)) == text


# ---------------------------------------------------------- (f) BDD / Guard
GUARD_PROPS = ("a", "b", "c")
GUARD_VALS = S.all_valuations(GUARD_PROPS)


@settings(max_examples=300, **SETTINGS)
@given(f=S.propositional(3))
def test_guard_evaluation_and_formula_round_trip(f):
    g = guard_from_ast(f)
    for v in GUARD_VALS:
        assert g.evaluate(v) == ref.eval_prop(f, v)
    text = g.to_formula()
    assert guard_from_ast(parse_guard(text)) == g, text
    assert g.count(GUARD_PROPS) == sum(ref.eval_prop(f, v) for v in GUARD_VALS)
    assert g.count(GUARD_PROPS + ("d",)) == 2 * g.count(GUARD_PROPS)
    assert g.count(("c", "a", "b")) == g.count(GUARD_PROPS)
    assert g.support <= set(GUARD_PROPS)
    for p in GUARD_PROPS:
        if p in g.support:
            with pytest.raises(ValueError):
                g.count(tuple(q for q in GUARD_PROPS if q != p))
    w = g.witness()
    if g.is_false():
        assert w is None
    else:
        assert g.evaluate(w)
    assert g.is_true() == all(g.evaluate(v) for v in GUARD_VALS)
    assert g.is_false() == (not any(g.evaluate(v) for v in GUARD_VALS))


@settings(max_examples=300, **SETTINGS)
@given(f=S.propositional(3), care=S.propositional_any(2))
def test_guard_to_formula_with_care_set(f, care):
    g, c = guard_from_ast(f), guard_from_ast(care)
    text = g.to_formula(c)
    h = guard_from_ast(parse_guard(text))
    assert (h & c) == (g & c), (text, c.to_formula())
    for v in GUARD_VALS:
        if c.evaluate(v):
            assert h.evaluate(v) == ref.eval_prop(f, v)
    # The cover is exact on the care set, prime and irredundant.
    cover = g.cover(c)
    cubes = [Guard.cube(cube) for cube in cover]
    assert (Guard.any_of(cubes) & c) == (g & c)
    allowed = g | ~c
    for cube, node in zip(cover, cubes):
        assert node.implies(allowed)
        for p in cube:  # prime: no literal can be dropped
            bigger = Guard.cube({q: val for q, val in cube.items() if q != p})
            assert not bigger.implies(allowed), (cover, p)
    for i in range(len(cubes)):  # irredundant: no cube can be dropped
        rest = Guard.any_of(cubes[:i] + cubes[i + 1 :])
        assert not (g & c).implies(rest), (cover, i)


@settings(max_examples=200, **SETTINGS)
@given(
    f=S.propositional(3),
    h=S.propositional_any(2),
    order=st.permutations(GUARD_PROPS),
    partial=st.dictionaries(st.sampled_from(GUARD_PROPS), st.booleans()),
    quant=st.sets(st.sampled_from(GUARD_PROPS)),
    subst_var=st.sampled_from(GUARD_PROPS),
)
def test_raw_bdd_operations(f, h, order, partial, quant, subst_var):
    b = BDD()
    for p in order:
        b.declare(p)

    def build(g: ast.Formula) -> int:
        match g:
            case ast.Const(value=v):
                return TRUE if v else FALSE
            case ast.Prop(name=n):
                return b.var(n)
            case ast.Not(arg=a):
                return b.not_(build(a))
            case ast.And(left=x, right=y):
                return b.and_(build(x), build(y))
            case ast.Or(left=x, right=y):
                return b.or_(build(x), build(y))
            case ast.Implies(left=x, right=y):
                return b.implies(build(x), build(y))
            case ast.Iff(left=x, right=y):
                return b.iff(build(x), build(y))
        raise TypeError(g)

    u, w = build(f), build(h)
    truth = {v: ref.eval_prop(f, v) for v in GUARD_VALS}
    for v in GUARD_VALS:
        assert b.evaluate(u, v) == truth[v]
    # Canonicity: equal functions are equal nodes.
    same = all(truth[v] == ref.eval_prop(h, v) for v in GUARD_VALS)
    assert (u == w) == same
    # support
    sup = {p for p in GUARD_PROPS if any(truth[v] != truth[v ^ {p}] for v in GUARD_VALS)}
    assert b.support(u) == sup
    # restrict
    r = b.restrict(u, partial)
    for v in GUARD_VALS:
        fixed = frozenset(p for p in GUARD_PROPS if (partial[p] if p in partial else p in v))
        assert b.evaluate(r, v) == truth[fixed]
    # exists
    e = b.exists(u, quant)
    q = sorted(quant)
    for v in GUARD_VALS:
        expect = any(
            truth[(v - set(q)) | {p for p, bit in zip(q, bits) if bit}]
            for bits in itertools.product((False, True), repeat=len(q))
        )
        assert b.evaluate(e, v) == expect
    # compose: simultaneous substitution (subst_var := h, and h's own variables stay)
    c = b.compose(u, {subst_var: w, "zz_unknown": TRUE})
    for v in GUARD_VALS:
        hv = ref.eval_prop(h, v)
        fixed = (v - {subst_var}) | ({subst_var} if hv else set())
        assert b.evaluate(c, v) == truth[fixed]
    # count, pick, paths
    assert b.count(u, GUARD_PROPS) == sum(truth.values())
    assert b.count(u, tuple(reversed(order))) == sum(truth.values())
    pick = b.pick(u)
    if u == FALSE:
        assert pick is None
    else:
        assert b.evaluate(u, frozenset(p for p, val in pick.items() if val))
    cubes = list(b.paths(u))
    covered = set()
    for cube in cubes:
        members = {v for v in GUARD_VALS if all((p in v) == val for p, val in cube.items())}
        assert not (members & covered), "paths must be disjoint"
        covered |= members
    assert covered == {v for v in GUARD_VALS if truth[v]}
    # translate into another manager, with a renaming
    other = BDD()
    t = b.translate(u, other, {"a": "x"})
    for v in GUARD_VALS:
        renamed = frozenset("x" if p == "a" else p for p in v)
        assert other.evaluate(t, renamed) == truth[v]


# ------------------------------------------------------------------ (g) tables
@settings(max_examples=100, **SETTINGS)
@given(f=st.one_of(S.ltl(3), S.sequencing(2), S.rich()), domain=st.one_of(st.none(), st.sampled_from(DOMAINS)))
def test_tables_agree_with_step(f, domain):
    m = compiled(to_text(f), domain)
    t = m.tables
    k = len(m.propositions)
    assert t.next_state.shape == (m.num_states, 1 << k)
    assert list(t.terminal) == [u in m.terminal for u in m.states]
    for vid in range(1 << k):
        labels = t.labels_of(vid)
        assert t.valuation_id(labels) == vid
        assert bool(t.possible[vid]) == m.is_possible(labels)
        for u in m.states:
            if not t.possible[vid]:
                with pytest.raises(ValueError):
                    m.step(u, labels)
                with pytest.raises(ValueError):
                    t.step(np.array([u]), np.array([vid]))
                continue
            v, r = m.step(u, labels)
            nv, nr = t.step(np.array([u]), np.array([vid]))
            assert (int(nv[0]), float(nr[0])) == (v, r)
    # Batched over everything possible at once (broadcasting).
    vids = np.flatnonzero(t.possible)
    states = np.repeat(np.arange(m.num_states), len(vids))
    all_vids = np.tile(vids, m.num_states)
    nv, nr = t.step(states, all_vids)
    expect = [m.step(int(u), t.labels_of(int(x))) for u, x in zip(states, all_vids)]
    assert [int(x) for x in nv] == [e[0] for e in expect]
    assert [float(x) for x in nr] == [e[1] for e in expect]
    truth = np.array([[p in t.labels_of(int(x)) for p in m.propositions] for x in vids], dtype=bool).reshape(
        len(vids), k
    )
    assert list(t.valuation_ids(truth)) == list(vids)


@settings(max_examples=40, **SETTINGS)
@given(f=st.one_of(S.ltl(3), S.rich()), domain=st.sampled_from(DOMAINS), seed=st.integers(0, 2**32 - 1))
def test_tables_ignore_guards_outside_the_domain(f, domain, seed):
    """Guards may say anything outside the domain; the tables must still mark it impossible."""
    m = compiled(to_text(f), domain)
    rnd = random.Random(seed)
    outside = ~m.domain
    widened = []
    done = set()
    for e in m.edges:
        if e.source not in done and rnd.random() < 0.8:
            done.add(e.source)
            widened.append(Edge(e.source, e.target, e.guard | outside, e.reward))
        else:
            widened.append(e)
    w = m.with_changes(edges=tuple(widened))
    t = w.tables
    for vid in range(1 << len(w.propositions)):
        labels = t.labels_of(vid)
        assert bool(t.possible[vid]) == w.is_possible(labels)
        for u in w.states:
            if t.possible[vid]:
                assert int(t.next_state[u, vid]) == w.transition(u, labels)[0]
            else:
                assert int(t.next_state[u, vid]) == -1
                with pytest.raises(ValueError):
                    t.step(np.array([u]), np.array([vid]))
    assert rmdsl.minimize(w).to_dict() == m.to_dict()
    assert rmdsl.equivalent(w, m)


def test_tables_step_reports_impossible_valuation_under_2d_broadcast():
    m = rmdsl.compile_formula("F a & X b", domain="!(a & b)")
    with pytest.raises(ValueError, match="impossible"):
        m.tables.step(np.array([0, 1]), np.array([[0], [3]]))


# ------------------------------------------------------------- (h) equivalence
def _outputs(m: RewardMachine, trace):
    return _simulate(m, m.initial, trace)


def _table(m: RewardMachine, vals):
    """(state, valuation) -> (next state, reward), read off ``transition`` once."""
    return {(u, x): m.transition(u, x) for u in m.states for x in vals}


def _brute_first_difference(m1, m2, vals, max_len: int) -> int | None:
    """Length of the shortest trace (<= max_len) on which m1, m2 differ, by brute force
    over every trace (level by level: the frontier holds one entry per trace, not per state pair)."""
    if (m1.initial in m1.terminal) != (m2.initial in m2.terminal):
        return 0
    t1, t2 = _table(m1, vals), _table(m2, vals)
    frontier = [(m1.initial, m2.initial)]
    for n in range(1, max_len + 1):
        nxt = []
        for p, q in frontier:
            for x in vals:
                p2, r1 = t1[(p, x)]
                q2, r2 = t2[(q, x)]
                if r1 != r2 or (p2 in m1.terminal) != (q2 in m2.terminal):
                    return n
                nxt.append((p2, q2))
        frontier = nxt
    return None


def _same_language(m1, m2, vals) -> bool:
    """Whether m1, m2 accept the same traces (exact, by BFS over state pairs)."""
    start = (m1.initial, m2.initial)
    seen, queue = {start}, deque([start])
    while queue:
        p, q = queue.popleft()
        if (p in m1.accepting) != (q in m2.accepting):  # initial states never accept (non-empty traces)
            return False
        for x in vals:
            nxt = (m1.transition(p, x)[0], m2.transition(q, x)[0])
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    return True


def _exact_first_difference(m1, m2, vals) -> int | None:
    """Shortest difference length by BFS over state pairs with concrete valuations."""
    start = (m1.initial, m2.initial)
    if (start[0] in m1.terminal) != (start[1] in m2.terminal):
        return 0
    dist = {start: 0}
    queue = deque([start])
    while queue:
        p, q = queue.popleft()
        for x in vals:
            p2, r1 = m1.transition(p, x)
            q2, r2 = m2.transition(q, x)
            if r1 != r2 or (p2 in m1.terminal) != (q2 in m2.terminal):
                return dist[(p, q)] + 1
            if (p2, q2) not in dist:
                dist[(p2, q2)] = dist[(p, q)] + 1
                queue.append((p2, q2))
    return None


def _rewrite(f: ast.Formula, choice: int) -> ast.Formula:
    """A formula equivalent to ``f``, by a propositional identity."""
    rules = [
        lambda g: ast.Not(ast.Not(g)),
        lambda g: ast.Or(g, ast.Const(False)),
        lambda g: ast.And(g, ast.Or(ast.Prop("a"), ast.Not(ast.Prop("a")))),
        lambda g: ast.Implies(ast.Const(True), g),
        lambda g: ast.Iff(g, ast.Const(True)),
    ]
    return rules[choice % len(rules)](f)


#: Pairs (lhs(g), rhs(g)) of equivalent LTLf formulas.
IDENTITIES = [
    lambda g: (ast.Eventually(g), ast.Until(ast.Const(True), g)),
    lambda g: (ast.Always(g), ast.Release(ast.Const(False), g)),
    lambda g: (ast.WeakNext(g), ast.Not(ast.Next(ast.Not(g)))),
    lambda g: (ast.Eventually(g), ast.Not(ast.Always(ast.Not(g)))),
    lambda g: (ast.Until(g, ast.Prop("b")), ast.Not(ast.Release(ast.Not(g), ast.Not(ast.Prop("b"))))),
    lambda g: (ast.Always(ast.Always(g)), ast.Always(g)),
    lambda g: (ast.Next(ast.Eventually(g)), ast.Eventually(ast.Next(g))),
    lambda g: (ast.Until(ast.Prop("a"), g), ast.Or(g, ast.And(ast.Prop("a"), ast.Next(ast.Until(ast.Prop("a"), g))))),
    lambda g: (ast.Release(ast.Prop("a"), g), ast.And(g, ast.Or(ast.Prop("a"), ast.WeakNext(ast.Release(ast.Prop("a"), g))))),
]


def _perturb(f: ast.Formula, k: int, new: str) -> ast.Formula:
    """``f`` with its ``k``-th proposition occurrence (mod their number) renamed to ``new``."""
    occurrences = []

    def walk(g):
        if isinstance(g, ast.Prop):
            occurrences.append(g)
        for name in ("arg", "left", "right"):
            if hasattr(g, name):
                walk(getattr(g, name))

    walk(f)
    if not occurrences:
        return f
    target = occurrences[k % len(occurrences)]
    seen = [0]

    def go(g):
        if isinstance(g, ast.Prop):
            hit = g is target and seen[0] == 0
            if g is target:
                seen[0] += 1
            return ast.Prop(new) if hit else g
        if isinstance(g, ast.UNARY):
            return type(g)(go(g.arg))
        if isinstance(g, ast.BINARY):
            return type(g)(go(g.left), go(g.right))
        return g

    return go(f)


perturbed = st.tuples(st.one_of(S.rich(), S.ltl(3)), st.integers(0, 10), S.props).map(
    lambda t: (t[0], _perturb(t[0], t[1], t[2]))
)

pairs = st.one_of(
    st.tuples(S.ltl(2), S.ltl_any(2)),
    st.tuples(S.rich(), S.rich()),
    perturbed,
    perturbed,
    st.tuples(S.ltl(2), st.integers(0, 4)).map(lambda t: (t[0], _rewrite(t[0], t[1]))),
    st.tuples(S.ltl(2), st.integers(0, len(IDENTITIES) - 1)).map(lambda t: IDENTITIES[t[1]](t[0])),
)


@settings(max_examples=200, **SETTINGS)
@given(pair=pairs)
def test_equivalence_agrees_with_brute_force(pair):
    f1, f2 = pair
    m1, m2 = compiled(to_text(f1)), compiled(to_text(f2))
    vals = S.all_valuations()
    brute = _brute_first_difference(m1, m2, vals, 4)
    exact = _exact_first_difference(m1, m2, vals)
    if brute is not None:
        assert exact == brute
    eq = rmdsl.equivalent(m1, m2)
    d = rmdsl.find_difference(m1, m2)
    assert eq == (d is None) == (exact is None), (to_text(f1), to_text(f2))
    if d is not None:
        assert len(d.trace) == exact  # shortest
        a, b = _outputs(m1, d.trace), _outputs(m2, d.trace)
        if d.trace:
            assert a[:-1] == b[:-1] and a[-1] != b[-1]
            assert (a[-1][0], b[-1][0]) == d.rewards
            assert (a[-1][1], b[-1][1]) == d.terminated
        assert isinstance(d.describe(), str)
    # Formulas with the same language compile to equivalent machines. (Not the
    # converse: rewards are paid on *becoming* accepting and both verdict sinks
    # are silent, so e.g. `WX a` and `WX b` are reward-equivalent.)
    if _same_language(m1, m2, vals):
        assert eq
        assert all(ref.satisfies(f1, t) == ref.satisfies(f2, t) for t in ALL_SHORT)


def _check_find_difference(m1, m2, vals) -> None:
    brute = _brute_first_difference(m1, m2, vals, 4)
    exact = _exact_first_difference(m1, m2, vals)
    if brute is not None:
        assert exact == brute
    elif exact is not None:
        assert exact > 4
    d = rmdsl.find_difference(m1, m2)
    assert rmdsl.equivalent(m1, m2) == (d is None) == (exact is None)
    if d is None:
        return
    assert len(d.trace) == exact  # shortest
    a, b = _outputs(m1, d.trace), _outputs(m2, d.trace)
    if d.trace:
        assert a[:-1] == b[:-1] and a[-1] != b[-1]
        assert (a[-1][0], b[-1][0]) == d.rewards
        assert (a[-1][1], b[-1][1]) == d.terminated
    else:
        assert d.terminated == (m1.initial in m1.terminal, m2.initial in m2.terminal)


def test_find_difference_is_shortest_with_a_long_detour():
    """The difference at state 4 is 3 steps away via state 1 and 4 steps via 2, 3."""
    a = Guard.var("a")
    R = rmdsl.Reward.of

    def machine(last_reward: float) -> RewardMachine:
        edges = [
            Edge(0, 1, a), Edge(0, 2, ~a),
            Edge(1, 4, Guard.true()),
            Edge(2, 3, Guard.true()),
            Edge(3, 4, Guard.true()),
            Edge(4, 4, a, R(last_reward)), Edge(4, 4, ~a),
        ]
        return RewardMachine(propositions=("a",), num_states=5, initial=0, edges=tuple(edges))

    m1, m2 = machine(1.0), machine(0.0)
    d = rmdsl.find_difference(m1, m2)
    assert d is not None and len(d.trace) == 3
    assert "a" in d.trace[0] and "a" in d.trace[2]
    assert d.rewards == (R(1.0), R(0.0)) and d.terminated == (False, False)
    _check_find_difference(m1, m2, S.all_valuations(("a",)))


@settings(max_examples=300, **SETTINGS)
@given(data=st.data())
def test_find_difference_on_random_machines(data):
    m1 = data.draw(S.reward_machines(), label="m1")
    m2 = data.draw(st.one_of(S.perturbed_machine(m1), S.reward_machines()), label="m2")
    vals = S.all_valuations(S.MACHINE_PROPS)
    _check_find_difference(m1, m2, vals)
    # Minimisation keeps random machines equivalent, is idempotent, and never grows them.
    small = rmdsl.minimize(m1)
    assert small.num_states <= m1.num_states
    assert rmdsl.equivalent(small, m1)
    assert rmdsl.minimize(small).to_dict() == small.to_dict()
    for t in S.all_traces(3, S.MACHINE_PROPS):
        assert small.accepts(t) == m1.accepts(t)


@settings(max_examples=80, **SETTINGS)
@given(f=S.ltl(2), choice=st.integers(0, 4), identity=st.integers(0, len(IDENTITIES) - 1))
def test_identities_give_equivalent_machines(f, choice, identity):
    assert rmdsl.equivalent(compiled(to_text(f)), compiled(to_text(_rewrite(f, choice))))
    lhs, rhs = IDENTITIES[identity](f)
    assert rmdsl.equivalent(compiled(to_text(lhs)), compiled(to_text(rhs))), (to_text(lhs), to_text(rhs))


@settings(max_examples=40, **SETTINGS)
@given(f=S.ltl(2))
def test_equivalence_sees_rewards(f):
    m1 = rmdsl.compile_formula(to_text(f), reward=1.0)
    m2 = rmdsl.compile_formula(to_text(f), reward=2.0)
    ever_rewarded = any(e.reward.constant != 0 for e in m1.edges)
    assert rmdsl.equivalent(m1, m2) == (not ever_rewarded)
    d = rmdsl.find_difference(m1, m2)
    if d is not None:
        assert d.rewards == (rmdsl.Reward.of(1.0), rmdsl.Reward.of(2.0))
        assert m1.accepts(d.trace) and m2.accepts(d.trace)
