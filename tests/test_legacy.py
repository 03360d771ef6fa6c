"""Tests for the legacy reward-machine format (rmdsl.compiler.legacy).

The reference files are the ones of the original code (Toro Icarte et al.),
copied into ``examples/reference/legacy_rm`` (see its README). Some checks run
the files through an independent re-implementation of the original code's
transition logic (``_Original`` below: the dict keyed by guard string,
``evaluate_dnf`` on a string of event letters, first match, fall-off to -1 with
reward 0) and compare it step by step with the loaded machines.
"""

from __future__ import annotations

import random
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rmdsl
from tests.conftest import LEGACY_DIR
from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.automaton.raw import FALL_OFF_STATE, RawEdge, RawMachine, to_machine
from rmdsl.compiler.legacy import LEGACY_REWARDS, lint_legacy, load_legacy, parse_legacy, to_legacy
from rmdsl.errors import InputLimitError, RmdslError, SourceError

REFERENCE = LEGACY_DIR
NAMES = [
    "craft_t1",
    "craft_t10",
    "half_cheetah_t1",
    "half_cheetah_t2",
    "office_t1",
    "office_t2",
    "office_t3",
    "office_t4",
]

CTRL = Reward.of(0.0, {"reward_ctrl": 1.0})
INFO_V5 = {"reward_ctrl": -0.25, "reward_forward": 1.5, "x_position": 3.0}
INFO_V3 = {"reward_ctrl": -0.25, "reward_run": 1.5, "x_position": 3.0}


def ref(name: str) -> Path:
    return REFERENCE / f"{name}.txt"


def reimport(m: RewardMachine, filename: str | None = None) -> RewardMachine:
    return to_machine(parse_legacy(to_legacy(m), filename), legacy_semantics=True)


# ---------------------------------------------------------------- the original code, re-implemented
def _original_dnf(formula: str, true_props: str) -> bool:
    """The algorithm of the original ``evaluate_dnf`` (string-based)."""
    if "|" in formula:
        return any(_original_dnf(part, true_props) for part in formula.split("|"))
    if "&" in formula:
        return all(_original_dnf(part, true_props) for part in formula.split("&"))
    if formula.startswith("!"):
        return not _original_dnf(formula[1:], true_props)
    if formula == "True":
        return True
    if formula == "False":
        return False
    return formula in true_props


_EDGE_LINE = re.compile(r"\((\d+),(\d+),'([^']*)',(\w+)\(([^)]*)\)\)\s*(?:#.*)?")


class _Original:
    """The original RewardMachine's loading and stepping, over our test files.

    Lines are picked apart with a regex (enough for these files); nothing is
    evaluated.
    """

    def __init__(self, text: str) -> None:
        lines = [line.rstrip() for line in text.splitlines()]
        self.u0 = int(lines[0].split("#")[0])
        terminal = {int(x) for x in re.findall(r"\d+", lines[1].split("#")[0])}
        self.delta_u: dict[int, dict[str, int]] = {}
        self.delta_r: dict[int, dict[str, tuple[str, str]]] = {}
        for line in lines[2:]:
            m = _EDGE_LINE.fullmatch(line)
            assert m, line
            u1, u2, phi, fn, arg = int(m[1]), int(m[2]), m[3], m[4], m[5]
            if u1 in terminal:
                continue
            if u2 in terminal:
                u2 = -1
            self.delta_u.setdefault(u1, {})[phi] = u2
            self.delta_r.setdefault(u1, {})[phi] = (fn, arg)

    @staticmethod
    def _reward(fn: str, arg: str, info: dict) -> float:
        if fn == "ConstantRewardFunction":
            return float(arg)
        if fn == "RewardControl":
            return info["reward_ctrl"]
        if fn == "RewardForward":
            return info["reward_run"] + info["reward_ctrl"]
        if fn == "RewardBackwards":
            return -info["reward_run"] + info["reward_ctrl"]
        raise AssertionError(fn)

    def step(self, u1: int, true_props: str, info: dict) -> tuple[int, float, bool]:
        assert u1 != -1
        for phi, u2 in self.delta_u[u1].items():
            if _original_dnf(phi, true_props):
                fn, arg = self.delta_r[u1][phi]
                return u2, self._reward(fn, arg, info), u2 == -1
        return -1, 0.0, True


def _assert_same_as_original(text: str, traces: list[list[frozenset[str]]]) -> None:
    original = _Original(text)
    ours = to_machine(parse_legacy(text), legacy_semantics=True)
    for trace in traces:
        u_o, u = original.u0, ours.initial
        for labels in trace:
            u_o, r_o, done_o = original.step(u_o, "".join(sorted(labels)), INFO_V3)
            u, r = ours.step(u, labels, INFO_V5)
            done = u in ours.terminal
            assert (r, done) == (pytest.approx(r_o), done_o), (trace, labels)
            if done:
                break
            assert ours.state_label(u) == str(u_o)


def _random_traces(props: list[str], n: int, length: int, seed: int) -> list[list[frozenset[str]]]:
    rng = random.Random(seed)
    return [
        [frozenset(p for p in props if rng.random() < 0.3) for _ in range(length)] for _ in range(n)
    ]


# ---------------------------------------------------------------- reference files
def test_all_reference_files_are_there():
    assert sorted(p.stem for p in REFERENCE.glob("*.txt")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_reference_files_load(name):
    m = load_legacy(ref(name))
    assert isinstance(m, RewardMachine)
    assert m.name == name
    assert all(len(p) == 1 for p in m.propositions)
    assert list(m.propositions) == sorted(m.propositions)
    assert m.state_names[m.initial] == "0"


def test_half_cheetah_t1():
    m = rmdsl.load_legacy(ref("half_cheetah_t1"))
    assert m.num_states == 2
    assert m.terminal == frozenset()
    assert m.propositions == ("c", "d")
    assert {e.reward for e in m.edges} == {CTRL, Reward.of(1000)}
    assert m.transition(1, {"d"}) == (0, Reward.of(1000))
    assert m.transition(0, {"c"}) == (1, CTRL)
    assert m.step(0, set(), INFO_V5) == (0, -0.25)


def test_half_cheetah_t2():
    m = load_legacy(ref("half_cheetah_t2"))
    assert m.num_states == 6
    assert m.terminal == frozenset({5})
    assert m.state_names == ("0", "1", "2", "3", "4", "5")
    assert m.transition(4, {"a"}) == (5, Reward.of(1000))
    assert m.run([{"c"}, {"c", "e"}, {"c", "e", "f"}, {"c", "e", "f", "g"}, {"a"}]) == [0, 1, 2, 3, 4, 5]


@pytest.mark.parametrize("name", ["office_t1", "office_t2", "office_t3", "office_t4"])
def test_office_lint_reports_fall_off_on_n(name):
    findings = lint_legacy(ref(name))
    assert not [f for f in findings if f.code == "nondeterministic"]
    incomplete = [f for f in findings if f.code == "incomplete"]
    raw = parse_legacy(ref(name).read_text(), str(ref(name)))
    live = [s for s in raw.states if s not in raw.terminal]
    assert len(incomplete) == len(live)
    for f in incomplete:
        assert "{n}" in f.message and "fall off" in f.message
        assert f.severity == "warning"
        assert f.span is not None
    m = load_legacy(ref(name))
    sink = m.state_names.index(FALL_OFF_STATE)
    assert sink in m.terminal
    for u in m.states:
        if u not in m.terminal:
            assert m.transition(u, {"n"}) == (sink, Reward())


def test_office_t3_state_0():
    findings = lint_legacy(ref("office_t3"))
    at_0 = [f for f in findings if f.message.startswith("state 0:")]
    # 'e&!n' and '!e&f&!n' are disjoint; only 'n' falls off.
    assert [f.code for f in at_0] == ["incomplete"]
    assert "(missing: n)" in at_0[0].message
    assert at_0[0].span.line == 3


def test_craft_t10_overlaps_resolved_by_first_match():
    findings = lint_legacy(ref("craft_t10"))
    overlaps = [f for f in findings if f.code == "nondeterministic"]
    assert sorted(f.message.split(":")[0] for f in overlaps) == ["state 0", "state 1"]
    assert {f.span.line for f in overlaps} == {5, 8}  # the later, shadowed edges ('f')
    m = load_legacy(ref("craft_t10"))
    assert m.state_label(m.transition(0, {"a", "f"})[0]) == "1"  # 'a' comes before 'f'
    assert m.state_label(m.transition(1, {"c", "f"})[0]) == "3"
    assert FALL_OFF_STATE not in m.state_names  # complete, so nothing falls off


@pytest.mark.parametrize("name", ["craft_t1", "half_cheetah_t1", "half_cheetah_t2"])
def test_complete_files_lint_clean(name):
    codes = {f.code for f in lint_legacy(ref(name))}
    assert not codes & {"nondeterministic", "incomplete", "duplicate-guard", "legacy-incompatible"}


@pytest.mark.parametrize("name", NAMES)
def test_reference_round_trip(name):
    m = load_legacy(ref(name))
    text = to_legacy(m)
    again = to_machine(parse_legacy(text, str(ref(name))), legacy_semantics=True)
    assert rmdsl.equivalent(m, again)
    assert again.to_dict() == m.to_dict()
    assert to_legacy(again) == text
    assert "fall-off" not in text


@pytest.mark.parametrize("name", NAMES)
def test_reference_files_match_original_code(name):
    text = ref(name).read_text()
    props = list(parse_legacy(text).propositions)
    _assert_same_as_original(text, _random_traces(props, 300, 12, seed=len(name)))
    # The exported file behaves the same in the original code too.
    _assert_same_as_original(to_legacy(load_legacy(ref(name))), _random_traces(props, 100, 12, seed=1))


def test_fall_off_is_regenerated_not_exported():
    m = load_legacy(ref("office_t1"))
    assert m.state_names == ("0", "1", "2", FALL_OFF_STATE)
    text = to_legacy(m)
    assert text.splitlines()[1].startswith("[2]")
    assert len(text.splitlines()) == 2 + 4
    assert ",3," not in text


# ---------------------------------------------------------------- semantics details
OVERLAP = """0 # initial state
[3] # terminal state
(0,1,'a',ConstantRewardFunction(1))
(0,2,'a&b',ConstantRewardFunction(2))
(0,0,'!a&!c',ConstantRewardFunction(0))
(1,3,'True',RewardControl())
(2,3,'True',ConstantRewardFunction(5))
"""


def test_first_match_reproduces_original():
    m = to_machine(parse_legacy(OVERLAP), legacy_semantics=True)
    assert m.state_label(m.transition(0, {"a", "b"})[0]) == "1"  # not "2": the first edge wins
    assert m.transition(0, {"a", "b"})[1] == Reward.of(1)
    u, r = m.transition(0, {"c"})
    assert (m.state_label(u), r) == (FALL_OFF_STATE, Reward())
    every = [frozenset(s) for s in ([], ["a"], ["b"], ["c"], ["a", "b"], ["a", "c"], ["b", "c"], ["a", "b", "c"])]
    _assert_same_as_original(OVERLAP, [[x, y] for x in every for y in every])


def test_original_dnf_quirks_are_refused_or_matched():
    assert _original_dnf("a&b|!c", "ab") and not _original_dnf("a&b|!c", "ac")
    text = "0\n[]\n(0,0,'!!a|False&b|True&c',ConstantRewardFunction(1))\n(0,0,'!a',ConstantRewardFunction(2))\n"
    every = [frozenset(s) for s in ([], ["a"], ["b"], ["c"], ["a", "b"], ["b", "c"])]
    _assert_same_as_original(text, [[x] for x in every])


def test_duplicate_guard_string_replaces_in_place(tmp_path):
    text = """0
[]
(0,1,'a',ConstantRewardFunction(1))
(0,0,'!a',ConstantRewardFunction(0))
(0,2,'a',ConstantRewardFunction(5))
(1,1,'True',ConstantRewardFunction(0))
(2,2,'True',ConstantRewardFunction(0))
"""
    m = to_machine(parse_legacy(text), legacy_semantics=True)
    u, r = m.transition(0, {"a"})
    assert (m.state_label(u), r) == ("2", Reward.of(5))
    every = [frozenset(), frozenset("a")]
    _assert_same_as_original(text, [[x, y] for x in every for y in every])
    path = tmp_path / "dup.txt"
    path.write_text(text)
    dup = [f for f in lint_legacy(path) if f.code == "duplicate-guard"]
    assert len(dup) == 1 and dup[0].span.line == 5 and "line 3" in dup[0].message
    assert any(f.code == "unreachable" and "state 1" in f.message for f in lint_legacy(path))


def test_edges_from_terminal_states_are_skipped(tmp_path):
    text = "0\n[1]\n(0,1,'a',ConstantRewardFunction(1))\n(0,0,'!a',ConstantRewardFunction(0))\n(1,0,'True',ConstantRewardFunction(9))\n"
    m = to_machine(parse_legacy(text), legacy_semantics=True)
    assert m.terminal == frozenset({1})
    path = tmp_path / "t.txt"
    path.write_text(text)
    assert [f.span.line for f in lint_legacy(path) if f.code == "terminal-edge"] == [5]


def test_reward_functions_map_to_v5_info():
    text = "0\n[]\n(0,0,'a',RewardForward())\n(0,0,'b',RewardBackwards())\n(0,0,'!a&!b',RewardControl())\n"
    m = to_machine(parse_legacy(text), legacy_semantics=True)
    assert m.step(0, {"a"}, INFO_V5)[1] == pytest.approx(1.5 - 0.25)
    assert m.step(0, {"b"}, INFO_V5)[1] == pytest.approx(-1.5 - 0.25)
    assert m.step(0, set(), INFO_V5)[1] == pytest.approx(-0.25)
    assert m.reward_terms == ("reward_ctrl", "reward_forward")
    _assert_same_as_original(text, [[frozenset(s)] for s in ("", "a", "b", "ab")])
    assert to_legacy(m).count("RewardForward()") == 1
    assert to_legacy(m).count("RewardBackwards()") == 1
    assert LEGACY_REWARDS["RewardForward"] == Reward.of(0, {"reward_forward": 1, "reward_ctrl": 1})


def test_format_details_accepted():
    text = (
        "# a comment line\n"
        "0   # initial state\n"
        "\n"
        "[ 2, ]  # terminal states, trailing comma\n"
        '( 0 , 2 , "a" , ConstantRewardFunction(-0.5) , )  # double quotes\n'
        "(0,0,'!a',ConstantRewardFunction(1e3))\r\n"
    )
    m = to_machine(parse_legacy(text), legacy_semantics=True)
    assert m.transition(0, {"a"}) == (1, Reward.of(-0.5))
    assert m.transition(0, set()) == (0, Reward.of(1000))


def test_legacy_incompatible_lines_are_reported(tmp_path):
    path = tmp_path / "x.txt"
    path.write_text("0\n[]\n\n(0,0,'True',ConstantRewardFunction(0))\n# end\n")
    lines = [f.span.line for f in lint_legacy(path) if f.code == "legacy-incompatible"]
    assert lines == [3, 5]


# ---------------------------------------------------------------- export
def test_export_refuses_unsupported_rewards():
    g = Guard.var("a")
    m = RewardMachine(("a",), 1, 0, (Edge(0, 0, g, Reward.of(0.5, {"reward_ctrl": 2})), Edge(0, 0, ~g)))
    with pytest.raises(RmdslError, match=r"edge u0 -> u0 \[a\].*0\.5 \+ 2\*reward_ctrl"):
        to_legacy(m)
    m = RewardMachine(("a",), 1, 0, (Edge(0, 0, Guard.true(), Reward.of(0, {"reward_run": 1})),))
    with pytest.raises(RmdslError, match="no counterpart"):
        to_legacy(m)
    m = RewardMachine(("at_goal",), 1, 0, (Edge(0, 0, Guard.true()),))
    with pytest.raises(RmdslError, match="single-letter"):
        to_legacy(m)
    m = RewardMachine(("a",), 1, 0, (), terminal=frozenset({0}))
    with pytest.raises(RmdslError, match="initial state"):
        to_legacy(m)


def test_export_compiled_formula():
    m = rmdsl.compile_formula("F(a & X F b) & G !c")
    again = reimport(m)
    assert rmdsl.equivalent(m, again)


def test_export_keeps_rewarded_fall_off_state_explicit():
    # A terminal state named fall-off but entered with a reward is a real state.
    a = Guard.var("a")
    m = RewardMachine(
        ("a",), 2, 0, (Edge(0, 1, a, Reward.of(3)), Edge(0, 0, ~a)), terminal=frozenset({1}),
        state_names=("0", FALL_OFF_STATE),
    )
    text = to_legacy(m)
    assert "(0,1,'a',ConstantRewardFunction(3))" in text and text.splitlines()[1].startswith("[1]")
    assert rmdsl.equivalent(m, reimport(m))


def test_export_state_that_always_falls_off():
    raw = RawMachine(
        states=("0", "1"), initial="0", terminal=frozenset(),
        edges=(RawEdge("0", "1", Guard.var("a"), Reward.of(1)), RawEdge("0", "0", ~Guard.var("a"), Reward())),
        propositions=("a",),
    )
    m = to_machine(raw, legacy_semantics=True)
    text = to_legacy(m)
    assert "(1,1,'False',ConstantRewardFunction(0))" in text
    again = reimport(m)
    assert rmdsl.equivalent(m, again) and again.to_dict() == m.to_dict()
    _assert_same_as_original(text, [[frozenset("a"), frozenset()], [frozenset(), frozenset("a")]])


def test_export_with_domain_uses_dont_cares():
    a, b = Guard.var("a"), Guard.var("b")
    dom = ~(a & b)
    m = RewardMachine(("a", "b"), 1, 0, (Edge(0, 0, a & ~b, Reward.of(1)), Edge(0, 0, ~a, Reward())), domain=dom)
    text = to_legacy(m)
    assert "'a'" in text  # '!b' dropped: a & b cannot happen
    assert rmdsl.equivalent(m, reimport(m))


# ---------------------------------------------------------------- property test
PROPS = ("a", "b", "c", "d")
REWARDS = [Reward(), Reward.of(1), Reward.of(-2.5), Reward.of(1000), Reward.of(0.1), CTRL]

cubes = st.dictionaries(st.sampled_from(PROPS), st.booleans(), max_size=3)
guards = st.one_of(
    st.just(Guard.true()),
    st.just(Guard.false()),
    st.lists(cubes, min_size=1, max_size=3).map(lambda cs: Guard.any_of(Guard.cube(c) for c in cs)),
)


@st.composite
def raw_machines(draw):
    n = draw(st.integers(1, 4))
    states = tuple(str(i) for i in range(n))
    initial = draw(st.sampled_from(states))
    terminal = draw(st.frozensets(st.sampled_from(states)).map(lambda s: s - {initial}))
    edges = draw(
        st.lists(
            st.tuples(st.sampled_from(states), st.sampled_from(states), guards, st.sampled_from(REWARDS)),
            max_size=8,
        )
    )
    return RawMachine(
        states=states,
        initial=initial,
        terminal=terminal,
        edges=tuple(RawEdge(s, t, g, r) for s, t, g, r in edges),
        propositions=PROPS,
    )


traces = st.lists(st.lists(st.frozensets(st.sampled_from(PROPS)), max_size=6), min_size=1, max_size=5)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=raw_machines(), runs=traces)
def test_random_machines_round_trip(raw, runs):
    m1 = to_machine(raw, legacy_semantics=True)
    text = to_legacy(m1)
    m2 = to_machine(parse_legacy(text), legacy_semantics=True)
    assert rmdsl.equivalent(m1, m2), rmdsl.find_difference(m1, m2).describe()
    assert m2.state_names == m1.state_names
    assert to_legacy(m2) == text
    for trace in runs:
        u1, u2 = m1.initial, m2.initial
        for labels in trace:
            u1, r1 = m1.step(u1, labels, INFO_V5)
            u2, r2 = m2.step(u2, labels, INFO_V5)
            assert r1 == r2
            assert m1.state_label(u1) == m2.state_label(u2)
            assert (u1 in m1.terminal) == (u2 in m2.terminal)
            if u1 in m1.terminal:
                break
    _assert_same_as_original(text, runs)


# ---------------------------------------------------------------- broken input
GOOD_HEAD = "0 # initial state\n[2] # terminal state\n(0,0,'!a',ConstantRewardFunction(0))\n"
BROKEN = {
    "truncated tuple": (GOOD_HEAD + "(0,2,'a'\n(2,2,'a',ConstantRewardFunction(0))\n", 4),
    "truncated at end": (GOOD_HEAD + "(0,2,'a',ConstantRew", 4),
    "unknown reward function": (GOOD_HEAD + "(0,2,'a',Foo())\n", 4),
    "import as guard": (GOOD_HEAD + "(0,2,__import__('os'),ConstantRewardFunction(1))\n", 4),
    "import inside guard": (GOOD_HEAD + "(0,2,'__import__(\"os\")',ConstantRewardFunction(1))\n", 4),
    "import as reward": (GOOD_HEAD + "(0,2,'a',__import__('os').system('true'))\n", 4),
    "import as state": (GOOD_HEAD + "(__import__('os'),2,'a',ConstantRewardFunction(1))\n", 4),
    "parentheses": (GOOD_HEAD + "(0,2,'(a)',ConstantRewardFunction(1))\n", 4),
    "whitespace in guard": (GOOD_HEAD + "(0,2,'a | b',ConstantRewardFunction(1))\n", 4),
    "multi-letter proposition": (GOOD_HEAD + "(0,2,'ab',ConstantRewardFunction(1))\n", 4),
    "empty guard": (GOOD_HEAD + "(0,2,'',ConstantRewardFunction(1))\n", 4),
    "dangling operator": (GOOD_HEAD + "(0,2,'a|',ConstantRewardFunction(1))\n", 4),
    "escape in guard": (GOOD_HEAD + "(0,2,'\\x61',ConstantRewardFunction(1))\n", 4),
    "unterminated string": (GOOD_HEAD + "(0,2,'a,ConstantRewardFunction(1))\n", 4),
    "float id": (GOOD_HEAD + "(0,2.0,'a',ConstantRewardFunction(1))\n", 4),
    "string id": (GOOD_HEAD + "(0,'2','a',ConstantRewardFunction(1))\n", 4),
    "negative id": (GOOD_HEAD + "(0,-1,'a',ConstantRewardFunction(1))\n", 4),
    "name as initial": ("start\n[2]\n(0,2,'a',ConstantRewardFunction(1))\n", 1),
    "float in terminal list": ("0\n[2.5]\n(0,2,'a',ConstantRewardFunction(1))\n", 2),
    "target without edges": (GOOD_HEAD + "(0,3,'a',ConstantRewardFunction(1))\n", 4),
    "initial without edges": ("5\n[2]\n(0,2,'True',ConstantRewardFunction(1))\n", 1),
    "initial is terminal": ("2\n[2]\n(0,2,'True',ConstantRewardFunction(1))\n", 1),
    "constant without argument": (GOOD_HEAD + "(0,2,'a',ConstantRewardFunction())\n", 4),
    "constant with a string": (GOOD_HEAD + "(0,2,'a',ConstantRewardFunction('1'))\n", 4),
    "constant overflow": (GOOD_HEAD + "(0,2,'a',ConstantRewardFunction(1e999))\n", 4),
    "argument to RewardControl": (GOOD_HEAD + "(0,2,'a',RewardControl(1))\n", 4),
    "keyword argument": (GOOD_HEAD + "(0,2,'a',ConstantRewardFunction(c=1))\n", 4),
    "expression argument": (GOOD_HEAD + "(0,2,'a',ConstantRewardFunction(1+1))\n", 4),
    "two edges on a line": (GOOD_HEAD + "(0,2,'a',RewardControl()) (2,2,'a',RewardControl())\n", 4),
    "missing terminal list": ("0\n(0,0,'True',ConstantRewardFunction(0))\n", 2),
    "garbage": ("\x89PNG\r\n\x1a\n\x7fELF", 1),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_input_gives_source_error(case):
    text, line = BROKEN[case]
    with pytest.raises(SourceError) as info:
        parse_legacy(text, "broken.txt")
    err = info.value
    assert err.span is not None and err.span.line == line, err.render()
    rendered = err.render()
    assert rendered.startswith(f"broken.txt:{line}:")
    assert "^" in rendered


def test_guard_error_points_into_the_string():
    with pytest.raises(SourceError) as info:
        parse_legacy(GOOD_HEAD + "(0,2,'a&b&(c)',ConstantRewardFunction(1))\n")
    assert (info.value.span.line, info.value.span.column) == (4, 11)  # the '('


def test_garbage_bytes_from_file(tmp_path):
    for i, data in enumerate([b"\x00\x01\x02binary", b"0\n[]\n(0,0,'\xff',ConstantRewardFunction(0))\n", bytes(range(256))]):
        path = tmp_path / f"g{i}.txt"
        path.write_bytes(data)
        for fn in (load_legacy, lint_legacy):
            with pytest.raises(SourceError):
                fn(path)
    with pytest.raises(SourceError):
        load_legacy(tmp_path / "missing.txt")
    with pytest.raises(SourceError):
        load_legacy(tmp_path)


def test_oversized_input():
    with pytest.raises(InputLimitError):
        parse_legacy("0\n[]\n" + "#" * (2 << 20))


def test_deep_input_does_not_recurse():
    text = "0\n[]\n(0,0,'" + "!" * 200_000 + "a|" + "a&" * 20_000 + "a',ConstantRewardFunction(0))\n(0,0,'True',ConstantRewardFunction(1))\n"
    m = to_machine(parse_legacy(text), legacy_semantics=True)
    assert m.transition(0, set()) == (0, Reward.of(1))
    assert m.transition(0, {"a"}) == (0, Reward())


_SAMPLE = (
    "0 # initial state\n[2] # terminal state\n(0,0,'!a&!f',ConstantRewardFunction(0))\n"
    "(0,1,'a',RewardControl())\n(1,2,'b|c',ConstantRewardFunction(1))\n(1,1,'!b&!c',ConstantRewardFunction(0))\n"
)


@settings(max_examples=300, deadline=None)
@given(
    cuts=st.lists(st.tuples(st.integers(0, len(_SAMPLE)), st.integers(0, 6), st.text(max_size=4)), max_size=4)
)
def test_mutated_files_never_crash(cuts):
    text = _SAMPLE
    for pos, drop, insert in cuts:
        pos = min(pos, len(text))
        text = text[:pos] + insert + text[pos + drop :]
    try:
        raw = parse_legacy(text, "m.txt")
    except SourceError as exc:
        assert exc.render()
        return
    to_machine(raw, legacy_semantics=True)


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=60))
def test_random_text_never_crashes(text):
    try:
        parse_legacy(text)
    except SourceError as exc:
        assert exc.render()


def test_legacy_export_renames_to_letters_and_round_trips(tmp_path, capsys):
    from rmdsl.cli import main

    out = tmp_path / "t3.txt"
    from tests.conftest import TASKS

    task = str(TASKS / "ant/task3.rm")
    assert main(["compile", task, "-o", str(out), "--summary"]) == 0
    err = capsys.readouterr().err
    assert "renamed a=at_a,b=at_b,c=at_c,d=at_d" in err
    assert main(["check", "--equiv", task, str(out), "--rename", "a=at_a,b=at_b,c=at_c,d=at_d"]) == 0


def test_legacy_letters_keep_letters_and_fill_the_rest():
    from rmdsl.compiler.legacy import legacy_letters

    assert legacy_letters(("a", "b")) == {}
    assert legacy_letters(("a", "at_b", "c", "long")) == {"at_b": "b", "long": "d"}
