"""Domains derived from predicates agree with sampling the quantities, and keep machines small.

The oracle is brute force: evaluate the task's own predicates on many values
of the quantities (every constant, points between them, the infinities, NaN)
and collect the valuations that occur. Derived domains must allow every one
of them (soundness: the machine refuses valuations outside its domain at run
time), and, for predicates over one quantity, nothing else (exactness).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import rmdsl
from rmdsl.compiler import ltlf

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])

#: Constants on a grid of 0.5, so breakpoints often coincide; the grid of
#: 0.25 below then has a point inside every cell between two constants.
CONSTANTS = [c / 2 for c in range(-4, 5)]
LINE_SAMPLES = [c / 4 for c in range(-12, 13)] + [-math.inf, math.inf, math.nan]


def _valuations_of(task, samples) -> set[frozenset[str]]:
    return {task.labels(v) for v in samples}


def _allowed(task) -> set[frozenset[str]]:
    props = task.propositions
    out = set()
    for bits in itertools.product((False, True), repeat=len(props)):
        labels = frozenset(p for p, b in zip(props, bits) if b)
        if task.machine.is_possible(labels):
            out.add(labels)
    return out


# ------------------------------------------------- one quantity: exact
def _atom():
    op = st.sampled_from(["<", "<=", ">", ">=", "==", "!="])
    c = st.sampled_from(CONSTANTS).map(lambda v: f"{v:g}")
    compare = st.tuples(op, c).map(lambda t: f"x {t[0]} {t[1]}")
    flipped = st.tuples(c, op).map(lambda t: f"{t[0]} {t[1]} x")
    chain = st.tuples(c, st.sampled_from(["<", "<="]), st.sampled_from(["<", "<="]), c).map(
        lambda t: f"{t[0]} {t[1]} x {t[2]} {t[3]}"
    )
    return st.one_of(compare, flipped, chain)


def _predicate(earlier: list[str]):
    leaf = _atom() if not earlier else st.one_of(_atom(), _atom(), st.sampled_from(earlier))
    return st.recursive(
        leaf,
        lambda inner: st.one_of(
            inner.map(lambda a: f"!({a})"),
            st.tuples(inner, st.sampled_from(["&", "|"]), inner).map(lambda t: f"({t[0]}) {t[1]} ({t[2]})"),
        ),
        max_leaves=3,
    )


@st.composite
def line_tasks(draw):
    names: list[str] = []
    lines = ["task line", 'env "HalfCheetah-v5"']
    for i in range(draw(st.integers(1, 6))):
        lines.append(f"prop p{i} = {draw(_predicate(names))}")
        names.append(f"p{i}")
    lines.append("spec " + " | ".join(f"F p{i}" for i in range(len(names))))
    return "\n".join(lines) + "\n"


@settings(max_examples=80, **SETTINGS)
@given(text=line_tasks())
def test_line_domain_is_exactly_what_sampling_finds(text):
    try:
        task = rmdsl.parse_and_compile(text)
    except rmdsl.SourceError as exc:
        # e.g. every proposition can never hold, so the spec is decided at once
        assert "decided before the first step" in str(exc)
        return
    seen = _valuations_of(task, [{"x": v} for v in LINE_SAMPLES])
    # Propositions that can never hold are findings, not domain constraints.
    never = {f.message.split()[1] for f in task.findings if f.code == "never-holds"}
    assert never == set(task.propositions) - set().union(*seen), text
    assert seen == {v for v in _allowed(task) if not v & never}, text


# ------------------------------------------- boxes and discs: sound
@st.composite
def plane_tasks(draw):
    coord = st.sampled_from([-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0])
    radius = st.sampled_from([0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0])
    lines = ["task plane", 'env "Ant-v5"']
    points = {}
    for i in range(draw(st.integers(1, 3))):
        points[f"P{i}"] = (draw(coord), draw(coord))
        lines.append(f"point P{i} = ({points[f'P{i}'][0]:g}, {points[f'P{i}'][1]:g})")
    centre = st.sampled_from(sorted(points))
    shape = st.one_of(
        st.tuples(centre, radius).map(lambda t: f"near({t[0]}, {t[1]:g})"),
        st.tuples(centre, radius).map(lambda t: f"dist({t[0]}) < {t[1]:g}"),
        st.tuples(st.sampled_from(["x", "y"]), st.sampled_from(["<=", ">="]), coord).map(
            lambda t: f"{t[0]} {t[1]} {t[2]:g}"
        ),
    )
    n = draw(st.integers(2, 5))
    for i in range(n):
        parts = draw(st.lists(shape, min_size=1, max_size=2))
        lines.append(f"prop p{i} = " + " & ".join(parts))
    lines.append("spec " + " | ".join(f"F p{i}" for i in range(n)))
    return "\n".join(lines) + "\n", points


def _plane_samples(points) -> list[dict[str, float]]:
    rng = np.random.default_rng(0)
    xs = list(rng.uniform(-5, 5, 400))
    ys = list(rng.uniform(-5, 5, 400))
    out = [{"x": float(x), "y": float(y)} for x, y in zip(xs, ys)]
    # Points on and just around every circle and line the predicates can use.
    for (cx, cy), r in itertools.product(points.values(), [0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0]):
        for a in np.linspace(0, 2 * math.pi, 24, endpoint=False):
            for rr in (r, math.nextafter(r, -1), math.nextafter(r, 9)):
                out.append({"x": cx + rr * math.cos(a), "y": cy + rr * math.sin(a)})
    grid = [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0]
    out += [{"x": x, "y": y} for x in grid for y in grid]
    out += [{"x": math.nan, "y": 0.0}, {"x": math.inf, "y": 0.0}]
    return out


@settings(max_examples=30, **SETTINGS)
@given(case=plane_tasks())
def test_region_domain_allows_every_sampled_valuation(case):
    text, points = case
    try:
        task = rmdsl.parse_and_compile(text)
    except rmdsl.SourceError as exc:
        assert "decided before the first step" in str(exc)
        return
    for values in _plane_samples(points):
        labels = task.labels(values)
        assert task.machine.is_possible(labels), (text, values, sorted(labels))


# ------------------------------------------------ nested thresholds
def _thresholds(k: int, spec: str) -> str:
    props = "".join(f"prop p{i} = x >= {i}\n" for i in range(k))
    return f'task thresholds\nenv "HalfCheetah-v5"\n{props}spec {spec}\n'


@pytest.mark.parametrize("k", [8, 16, 32])
def test_nested_thresholds_stay_small(k, monkeypatch):
    built: list[int] = []
    real = ltlf.build_dfa

    def counting(*args, **kwargs):
        out = real(*args, **kwargs)
        built.append(len(out[0]))
        return out

    monkeypatch.setattr(ltlf, "build_dfa", counting)
    task = rmdsl.parse_and_compile(_thresholds(k, " & ".join(f"F p{i}" for i in range(k))))
    # p_{k-1} implies every other threshold: wait for it, then done. The
    # construction sees the k + 1 levels x can have reached (and the start),
    # not the 2**k sets of thresholds passed.
    assert task.machine.num_states == 2
    assert built == [k + 2]
    implications = [c.description for c in task.constraints if "implies" in c.description]
    assert len(implications) == k - 1  # p_i -> p_{i-1}, the rest follows by chaining
    assert task.labels({"x": 5.0}) == {f"p{i}" for i in range(min(k, 6))}


def test_sequence_of_nested_thresholds_has_one_state_per_goal():
    k = 16
    task = rmdsl.parse_and_compile(_thresholds(k, " then ".join(f"p{i}" for i in range(k))))
    assert task.machine.num_states == k + 1  # k goals to go, then done


def test_implications_are_found_between_intervals_too():
    task = rmdsl.parse_and_compile(
        'task t\nenv "HalfCheetah-v5"\nprop inner = 1 <= x <= 2\nprop outer = 0 <= x < 3\n'
        "prop left = x < 0\nspec inner then left\n"
    )
    d = task.machine.domain
    assert d.implies(rmdsl.Guard.var("inner") >> rmdsl.Guard.var("outer"))
    assert d.implies(~(rmdsl.Guard.var("outer") & rmdsl.Guard.var("left")))
    assert not task.machine.is_possible({"inner"})
    assert task.machine.is_possible(set())  # x = 2.5 (and NaN)


def test_concentric_discs_imply_each_other():
    task = rmdsl.parse_and_compile(
        'task t\nenv "Ant-v5"\npoint A = (1, 1)\nprop small = near(A, 0.5)\nprop big = near(A, 2)\n'
        "prop far = x >= 4\nspec small then far\n"
    )
    d = task.machine.domain
    assert d.implies(rmdsl.Guard.var("small") >> rmdsl.Guard.var("big"))
    assert d.implies(~(rmdsl.Guard.var("big") & rmdsl.Guard.var("far")))


# ------------------------------------------- linear predicates over one quantity: exact
COEFFICIENTS = ["2", "-1", "0.5", "3", "-0.1", "7"]


@st.composite
def linear_tasks(draw):
    """Tasks whose propositions compare monotone expressions of x (2*x, x - c, -x, x + x, x / k) with constants."""
    c = st.sampled_from(CONSTANTS + [0.1, 1 / 3]).map(lambda v: repr(v))
    expr = st.one_of(
        st.tuples(st.sampled_from(COEFFICIENTS), st.just("*x")).map("".join),
        st.tuples(st.just("x*"), st.sampled_from(COEFFICIENTS)).map("".join),
        c.map(lambda v: f"x - {v}"),
        c.map(lambda v: f"{v} - x"),
        st.just("x + x"),
        st.sampled_from(COEFFICIENTS).map(lambda k: f"x / {k}"),
        st.just("-x"),
    )
    op = st.sampled_from(["<", "<=", ">", ">=", "==", "!="])
    atom = st.one_of(st.tuples(expr, op, c).map(lambda t: f"{t[0]} {t[1]} {t[2]}"),
                     st.tuples(c, op, expr).map(lambda t: f"{t[0]} {t[1]} {t[2]}"))
    lines = ["task linear", 'env "HalfCheetah-v5"']
    n = draw(st.integers(1, 5))
    for i in range(n):
        lines.append(f"prop p{i} = {draw(atom)}")
    lines.append("spec " + " | ".join(f"F p{i}" for i in range(n)))
    return "\n".join(lines) + "\n"


def _line_samples_around() -> list[float]:
    """Every float within 4 ulps of where the strategy's predicates can switch, and a wide spread of others.

    From the strategy's own vocabulary, not from the analysis under test: a
    comparison of ``k*x``, ``x*k``, ``x/k``, ``x - c``, ``c - x``, ``x + x`` or
    ``-x`` with ``d`` switches near ``d/k``, ``d*k``, ``c + d``, ``c - d``,
    ``d/2`` or ``-d``.
    """
    consts = [float(v) for v in CONSTANTS + [0.1, 1 / 3]]
    ks = [float(k) for k in COEFFICIENTS]
    centres = set()
    for d in consts:
        centres |= {d, -d, d / 2}
        centres |= {d / k for k in ks} | {d * k for k in ks}
        centres |= {c + d for c in consts} | {c - d for c in consts}
    values = set(LINE_SAMPLES) | set(np.random.default_rng(1).uniform(-50, 50, 200).tolist())
    # x - c and c - x round at the scale of c, not of the centre c + d: x - (-2.0) <= 2.0 holds up to
    # x = 2.2e-16 (half an ulp of 2.0), where -1.5 - x < -1.5 already holds, so both hold there.
    for c in consts:
        for d in consts:
            for centre in (c + d, c - d, d - c):
                step = math.ulp(max(abs(c), abs(d), abs(centre))) / 2
                values |= {centre + j * step for j in range(-8, 9)}
    for centre in centres:
        for direction in (-math.inf, math.inf):
            v = centre
            for _ in range(4):
                values.add(v)
                v = math.nextafter(v, direction)
    return sorted(values, key=lambda v: (math.isnan(v), v))


LINEAR_SAMPLES = _line_samples_around()


@settings(max_examples=40, **SETTINGS)
@given(text=linear_tasks())
# Found by hypothesis: both hold for 1.1e-16 < x <= 2.2e-16, where the samples used to miss them.
@example(text='task linear\nenv "HalfCheetah-v5"\nprop p0 = x - -2.0 <= 2.0\nprop p1 = -1.5 - x < -1.5\nspec F p0 | F p1\n')
def test_linear_predicates_get_an_exact_line_domain(text):
    try:
        task = rmdsl.parse_and_compile(text)
    except rmdsl.SourceError as exc:
        assert "decided before the first step" in str(exc)
        return
    seen = set()
    with np.errstate(all="ignore"):
        for v in LINEAR_SAMPLES:
            seen.add(task.labels({"x": np.float64(v)}))
    never = {f.message.split()[1] for f in task.findings if f.code == "never-holds"}
    allowed = {v for v in _allowed(task) if not v & never}
    assert seen <= allowed, text  # sound: every valuation that occurs is in the domain
    assert seen == allowed, text  # and exact: the domain rules out every one that cannot occur


def test_scaled_thresholds_give_the_machine_plain_thresholds_give():
    def machine(b: str, a: str):
        text = (f'task t\nenv "rmdsl/PointMass1D-v0"\nprop at_b = {b}\nprop at_a = {a}\n'
                "spec either(at_b then at_a, at_a then at_b)\n")
        m = rmdsl.parse_and_compile(text).machine
        return len(m.states), len(m.edges)

    assert machine("x >= 2", "x <= -2") == (4, 7)
    for b, a in [("2*x >= 4", "-x >= 2"), ("x - 2 >= 0", "x + 2 <= 0"), ("0.5*x >= 1", "4 <= -2*x"),
                 ("x + x >= 4", "x / 2 <= -1"), ("3*x >= 6", "x*3 <= -6")]:
        assert machine(b, a) == (4, 7), (b, a)
