"""Tests for drawing reward machines: DOT text and rendered files."""

from __future__ import annotations

import os
import re
import subprocess

import pytest

import rmdsl
from rmdsl.automaton.guards import Guard
from rmdsl.automaton.machine import Edge, Reward, RewardMachine
from rmdsl.automaton.raw import RawEdge, RawMachine, to_machine
from rmdsl.errors import OutputError, RmdslError
from rmdsl.render import SUPPORTED_FORMATS, graphviz_render, have_dot, render
from rmdsl.render.dot import escape_html, escape_string, to_dot

needs_dot = pytest.mark.skipif(not have_dot(), reason="Graphviz 'dot' is not installed")

AMO = "!(a&b) & !(a&c) & !(a&d) & !(b&c) & !(b&d) & !(c&d)"
V = Guard.var


# graphviz writes one statement per line: a tab, then `s0 [a=b c="d e"]` (no commas, no `;`).
def node_lines(text: str) -> dict[str, str]:
    return {m.group(1): m.group(0) for m in re.finditer(r"^\t(s\d+) \[.*\]$", text, re.M)}


def edge_lines(text: str) -> dict[tuple[str, str], str]:
    return {(m.group(1), m.group(2)): m.group(0) for m in re.finditer(r"^\t(s\d+) -> (s\d+) \[.*\]$", text, re.M)}


def edge_label(line: str) -> str:
    m = re.search(r'label="((?:[^"\\]|\\.)*)"', line)
    assert m, line
    return m.group(1)


@pytest.fixture
def safety() -> RewardMachine:
    # u0 -a-> u1 -b-> u3 (accepting, not terminal); c anywhere -> u2 (rejecting sink).
    return rmdsl.compile_formula("F(a & X F b) & G !c")


@pytest.fixture
def weird() -> RewardMachine:
    a, b, c = V("a"), V("b"), V("c")
    return RewardMachine(
        propositions=("a", "b", "c"),
        num_states=3,
        initial=0,
        edges=(
            Edge(0, 1, a & ~c, Reward.of(1)),
            Edge(0, 1, a & c, Reward.of(5, {"reward_ctrl": 1})),
            Edge(0, 0, ~a, Reward.of(0, {"reward_ctrl": -0.5})),
            Edge(1, 2, b, Reward.of(1000)),
            Edge(1, 1, ~b, Reward()),
        ),
        terminal=frozenset({2}),
        accepting=frozenset({2}),
        state_names=('say "hi"', "a<b>&c", "back\\slash\nnewline"),
        name='the "odd" task\\n <b>&amp;',
    )


# -- DOT text ---------------------------------------------------------------


def test_dot_marks_initial_state(safety):
    text = to_dot(safety)
    assert re.search(r"^\t__start \[shape=point", text, re.M)
    assert f"__start -> s{safety.initial} [" in text
    assert text.startswith("digraph ") and text.rstrip().endswith("}")


def test_dot_has_every_state_with_its_label(safety):
    text = to_dot(safety)
    nodes = node_lines(text)
    assert sorted(nodes) == sorted(f"s{u}" for u in safety.states)
    for u in safety.states:
        assert f"label=<{safety.state_label(u)}" in nodes[f"s{u}"]


def test_dot_styles_terminal_and_accepting_states(safety):
    nodes = node_lines(to_dot(safety))
    (sink,) = safety.terminal
    (accepting,) = safety.accepting
    assert sink not in safety.accepting and accepting not in safety.terminal
    assert "fail" in nodes[f"s{sink}"] and "fillcolor" in nodes[f"s{sink}"]
    assert "peripheries=2" in nodes[f"s{accepting}"]
    assert "fail" not in nodes[f"s{accepting}"] and "success" not in nodes[f"s{accepting}"]
    for u in set(safety.states) - {sink, accepting}:
        assert "peripheries" not in nodes[f"s{u}"] and "fillcolor" not in nodes[f"s{u}"]


def test_dot_success_state():
    m = rmdsl.compile_formula("a then b")
    nodes = node_lines(to_dot(m))
    (goal,) = m.terminal
    assert goal in m.accepting
    line = nodes[f"s{goal}"]
    assert "success" in line and "peripheries=2" in line and "fillcolor" in line


def test_dot_success_and_fail_look_different():
    m = rmdsl.compile_formula("!b U a")
    nodes = node_lines(to_dot(m))
    (good,) = m.terminal & m.accepting
    (bad,) = m.terminal - m.accepting
    fill = lambda line: re.search(r'fillcolor="([^"]+)"', line).group(1)  # noqa: E731
    assert fill(nodes[f"s{good}"]) != fill(nodes[f"s{bad}"])


def test_dot_legacy_terminals_are_end_and_fall_off_is_fail():
    a, b = V("a"), V("b")
    raw = RawMachine(
        states=("start", "done"),
        initial="start",
        terminal=frozenset({"done"}),
        edges=(
            RawEdge("start", "done", a, Reward.of(1000, {"reward_ctrl": 1})),
            RawEdge("start", "start", ~a & ~b, Reward.of(0, {"reward_ctrl": 1})),
        ),
        propositions=("a", "b"),
        name="legacy",
    )
    m = to_machine(raw, legacy_semantics=True)
    text = to_dot(m)
    nodes = node_lines(text)
    names = {m.state_label(u): f"s{u}" for u in m.states}
    assert "end" in nodes[names["done"]] and "fail" not in nodes[names["done"]]
    assert "fail" in nodes[names["fall-off"]]
    edges = edge_lines(text)
    assert "dashed" in edges[(names["start"], names["fall-off"])]
    assert edge_label(edges[(names["start"], names["done"])]) == "a / 1000 + reward_ctrl"
    assert edge_label(edges[(names["start"], names["start"])]) == "!a & !b / reward_ctrl"


def test_dot_edge_labels_have_simplified_guards_and_rewards(safety):
    edges = edge_lines(to_dot(safety))
    (sink,) = safety.terminal
    (acc,) = safety.accepting
    for e in safety.edges:
        label = edge_label(edges[(f"s{e.source}", f"s{e.target}")])
        assert label == f"{e.guard.to_formula(safety.domain, order=safety.propositions)} / {e.reward}"
    assert edge_label(edges[("s1", f"s{acc}")]) == "b & !c / 1"
    assert edge_label(edges[(f"s{acc}", f"s{sink}")]) == "c / 0"


def test_dot_guards_use_the_domain_as_dont_cares():
    m = rmdsl.compile_formula("either(a then c then d then a, b then c then d then b)", domain=AMO)
    labels = {k: edge_label(v) for k, v in edge_lines(to_dot(m)).items()}
    assert labels[("s0", "s1")] == "a / 0"  # not "a & !b & !c & !d"
    assert "a / 1" in labels.values() and "b / 1" in labels.values()


def test_dot_one_arrow_per_pair_with_a_line_per_reward(weird):
    text = to_dot(weird)
    edges = edge_lines(text)
    assert len(re.findall(r"^\ts0 -> s1 ", text, re.M)) == 1
    label = edge_label(edges[("s0", "s1")])
    assert label.split("\\l")[:2] == ["a & !c / 1", "a & c / 5 + reward_ctrl"]
    assert label.endswith("\\l")  # several lines are left-aligned
    assert edge_label(edges[("s0", "s0")]) == "!a / -0.5*reward_ctrl"
    assert edge_label(edges[("s1", "s2")]) == "b / 1000"


def test_dot_merges_parallel_edges_with_equal_rewards():
    a, b = V("a"), V("b")
    m = RewardMachine(
        propositions=("a", "b"),
        num_states=2,
        initial=0,
        edges=(Edge(0, 1, a & b, Reward.of(1)), Edge(0, 1, a & ~b, Reward.of(1)), Edge(0, 0, ~a)),
        terminal=frozenset({1}),
    )
    assert edge_label(edge_lines(to_dot(m))[("s0", "s1")]) == "a / 1"


def test_dot_one_self_loop_per_state(safety):
    text = to_dot(safety)
    for u in safety.states:
        assert len(re.findall(rf"^\ts{u} -> s{u} ", text, re.M)) == (0 if u in safety.terminal else 1)


def test_dot_long_guards_are_wrapped():
    a, b, c, d, e = (V(x) for x in "abcde")
    g = (a & b & ~c) | (c & d & ~e) | (~a & e & d) | (b & e)
    m = RewardMachine(
        propositions=tuple("abcde"), num_states=2, initial=0,
        edges=(Edge(0, 1, g, Reward.of(1)), Edge(0, 0, ~g)), terminal=frozenset({1}),
    )  # fmt: skip
    label = edge_label(edge_lines(to_dot(m))[("s0", "s1")])
    lines = label.split("\\l")[:-1]
    assert len(lines) > 1 and all(len(line) <= 40 for line in lines)
    assert lines[-1].endswith(" / 1")
    joined = " ".join(line.strip() for line in lines)
    assert joined == g.to_formula(order=m.propositions) + " / 1"


def test_dot_title(safety):
    assert 'label="F(a & X F b) & G !c"' in to_dot(safety)
    assert 'label="My task"' in to_dot(safety, title="My task")
    text = to_dot(safety, title="")
    assert "labelloc" not in text and "F(a & X F b)" not in text


def test_dot_options(safety, weird):
    assert "rankdir=TB" in to_dot(safety, rankdir="TB")
    with pytest.raises(ValueError, match="rankdir"):
        to_dot(safety, rankdir="sideways")
    hidden = to_dot(weird, show_state_names=False)
    assert "say" not in hidden and "label=<u0>" in hidden
    assert "say &quot;hi&quot;" in to_dot(weird)


def test_dot_is_deterministic():
    texts = {to_dot(rmdsl.compile_formula("(!b U a) & F c & G !d")) for _ in range(3)}
    assert len(texts) == 1
    m = rmdsl.compile_formula("F a & F b & F c", domain="!(a&b) & !(a&c) & !(b&c)")
    assert to_dot(m) == to_dot(m)


def test_dot_escapes_names(weird):
    text = to_dot(weird)
    # Graph title: quotes and backslashes escaped; "\n" in the name stays literal.
    assert r'label="the \"odd\" task\\n <b>&amp;amp;"' in text  # Graphviz would decode a bare "&amp;"
    nodes = node_lines(text)
    assert "label=<say &quot;hi&quot;>" in nodes["s0"]
    assert "label=<a&lt;b&gt;&amp;c" in nodes["s1"]
    assert "back\\slash newline" in nodes["s2"]  # HTML label: control characters become spaces
    assert r'tooltip="back\\slash\nnewline (success)"' in nodes["s2"]
    # Every double-quoted string is well formed: no stray unescaped quote.
    for line in text.splitlines():
        stripped = re.sub(r'"(?:[^"\\]|\\.)*"', "", line)
        assert '"' not in stripped, line


def test_escape_helpers():
    assert escape_string('a"b\\c\nd\te') == 'a\\"b\\\\c\\nd e'
    assert escape_string("x\\") == "x\\\\"
    assert escape_string("a & b &lt; &#38;") == "a & b &amp;lt; &amp;#38;"
    assert escape_html("<&>\"'") == "&lt;&amp;&gt;&quot;&#39;"


def test_dot_text_runs_no_graphviz_program(monkeypatch, safety, tmp_path):
    # The DOT text is built in Python (the graphviz package); only laying it out runs `dot`.
    def no_process(*args, **kwargs):
        raise AssertionError(f"a process was started: {args}")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    text = to_dot(safety)
    assert text.startswith("digraph ") and "s0 -> s1" in text
    assert render(safety, tmp_path / "m.dot").read_text(encoding="utf-8") == text


# -- rendering to files -----------------------------------------------------


@pytest.fixture
def no_dot(monkeypatch):
    """Simulates a machine without Graphviz."""
    monkeypatch.setenv("PATH", "")
    assert not have_dot()


def test_render_dot_needs_no_graphviz(tmp_path, safety, no_dot):
    out = render(safety, tmp_path / "m.dot")
    assert out == tmp_path / "m.dot"
    assert out.read_text(encoding="utf-8") == to_dot(safety)
    gv = render(safety, tmp_path / "m.gv", rankdir="TB")
    assert "rankdir=TB" in gv.read_text(encoding="utf-8")


def test_render_without_dot_gives_clear_error(tmp_path, safety, no_dot):
    target = tmp_path / "m.png"
    with pytest.raises(RmdslError) as info:
        render(safety, target)
    msg = str(info.value)
    assert msg == (
        "Graphviz 'dot' not found: install it (Debian/Ubuntu: apt-get install graphviz; "
        "macOS: brew install graphviz) or render to .dot"
    )
    assert not target.exists() and list(tmp_path.iterdir()) == []


def test_render_missing_dot_via_which(tmp_path, safety, monkeypatch):
    monkeypatch.setattr(graphviz_render, "_find_dot", lambda: None)
    assert not have_dot()
    for suffix in (".svg", ".pdf"):
        with pytest.raises(RmdslError, match="apt-get install graphviz"):
            render(safety, tmp_path / f"m{suffix}")


def test_render_unknown_format(tmp_path, safety):
    with pytest.raises(ValueError) as info:
        render(safety, tmp_path / "m.jpeg")
    for fmt in SUPPORTED_FORMATS:
        assert f".{fmt}" in str(info.value)
    with pytest.raises(ValueError, match=r"\.svg"):
        render(safety, tmp_path / "noext")
    with pytest.raises(ValueError, match="unsupported"):
        render(safety, tmp_path / "m.png", format="gif")
    assert list(tmp_path.iterdir()) == []


def test_render_explicit_format_overrides_suffix(tmp_path, safety, no_dot):
    out = render(safety, tmp_path / "diagram.txt", format="dot")
    assert out.read_text(encoding="utf-8").startswith("digraph ")
    out = render(safety, tmp_path / "UPPER.DOT")
    assert out.read_text(encoding="utf-8").startswith("digraph ")


def test_render_is_atomic(tmp_path, safety, monkeypatch):
    target = tmp_path / "m.svg"
    target.write_text("old")

    def broken(text, fmt):
        raise RmdslError("boom")

    monkeypatch.setattr(graphviz_render, "_run_dot", broken)
    with pytest.raises(RmdslError, match="boom"):
        render(safety, target)
    assert target.read_text() == "old"

    def failing_write(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(graphviz_render.os, "replace", failing_write)
    # A failed write is an OutputError naming the path (rmdsl.fileio), never a silent success.
    with pytest.raises(OutputError, match="m.dot: disk full"):
        render(safety, tmp_path / "m.dot")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.svg"]  # no temp file left behind


def test_render_replaces_existing_file(tmp_path, safety):
    target = tmp_path / "m.dot"
    target.write_text("old")
    render(safety, target)
    assert target.read_text(encoding="utf-8") == to_dot(safety)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.dot"]
    if os.name == "posix":
        umask = os.umask(0)
        os.umask(umask)
        assert target.stat().st_mode & 0o777 == 0o666 & ~umask


@needs_dot
def test_render_png(tmp_path, safety):
    out = render(safety, tmp_path / "m.png")
    data = out.read_bytes()
    assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.png"]


@needs_dot
def test_render_svg_and_pdf(tmp_path, safety):
    svg = render(safety, tmp_path / "m.svg").read_text(encoding="utf-8")
    assert "<svg" in svg
    assert "b &amp; !c / 1" in svg and "fail" in svg
    pdf = render(safety, tmp_path / "m.pdf").read_bytes()
    assert pdf.startswith(b"%PDF")


@needs_dot
def test_render_escaped_names_survive_graphviz(tmp_path, weird):
    svg = render(weird, tmp_path / "m.svg").read_text(encoding="utf-8")
    assert "the &quot;odd&quot; task\\n &lt;b&gt;&amp;amp;" in svg
    assert "say &quot;hi&quot;" in svg
    assert "a&lt;b&gt;&amp;c" in svg
    assert "back\\slash newline" in svg


@needs_dot
@pytest.mark.parametrize(
    "text, domain",
    [
        ("F(a & X F b) & G !c", None),
        ("either(a then c then d then a, b then c then d then b)", AMO),
        ("a then b then c then d then e then f", None),
        ("G F a", None),
        ("false", None),
        ("F a & F b & F c & F d", AMO),
    ],
)
@pytest.mark.parametrize("rankdir", ["LR", "TB"])
def test_render_compiled_machines(tmp_path, text, domain, rankdir):
    m = rmdsl.compile_formula(text, domain=domain)
    out = render(m, tmp_path / "m.svg", rankdir=rankdir)
    svg = out.read_text(encoding="utf-8")
    assert "<svg" in svg
    for u in m.states:
        assert f">{m.state_label(u)}<" in svg


def test_dot_leaves_out_edges_impossible_in_the_domain():
    a, b = V("a"), V("b")
    m = RewardMachine(
        propositions=("a", "b"),
        num_states=2,
        initial=0,
        edges=(Edge(0, 1, a, Reward.of(1)), Edge(0, 0, ~a & ~b), Edge(0, 0, b & ~a, Reward.of(7))),
        terminal=frozenset({1}),
        domain=~b,
    )
    edges = edge_lines(to_dot(m))
    assert edge_label(edges[("s0", "s0")]) == "!a / 0"
    assert "7" not in edges[("s0", "s0")]


def test_dot_wide_self_loop_labels_widen_their_state():
    m = rmdsl.compile_formula("(!b U a) & F c & G !d")
    nodes = node_lines(to_dot(m))
    assert "shape=ellipse" in nodes[f"s{m.initial}"]  # loop "!b & !a & !c & !d / 0"
    assert "shape=ellipse" not in node_lines(to_dot(m, rankdir="TB"))[f"s{m.initial}"]
    assert "rankdir=TB" in to_dot(m, rankdir="tb")


def test_graphviz_errors_become_rmdsl_errors(tmp_path, safety, monkeypatch):
    import graphviz

    def missing(*args, **kwargs):
        raise graphviz.ExecutableNotFound(["dot", "-Tsvg"])

    monkeypatch.setattr(graphviz_render, "_find_dot", lambda: "/usr/bin/dot")  # found, then gone
    monkeypatch.setattr(graphviz, "pipe", missing)
    with pytest.raises(RmdslError) as info:
        render(safety, tmp_path / "m.svg")
    assert str(info.value) == graphviz_render.DOT_NOT_FOUND

    def failing(*args, **kwargs):
        raise graphviz.CalledProcessError(1, ["dot", "-Tsvg"], output=b"", stderr=b"Error: syntax error in line 1")

    monkeypatch.setattr(graphviz, "pipe", failing)
    with pytest.raises(RmdslError, match=r"failed to render svg \(exit status 1\): Error: syntax error in line 1"):
        render(safety, tmp_path / "m.svg")
    assert list(tmp_path.iterdir()) == []


@needs_dot
def test_render_png_is_at_144_dpi(tmp_path, safety):
    # graphviz.pipe takes no -Gdpi, so the dpi is a graph attribute: the PNG is twice
    # the size in pixels that the SVG is in points (1/72 inch).
    data = render(safety, tmp_path / "m.png").read_bytes()
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")  # IHDR
    svg = render(safety, tmp_path / "m.svg").read_text(encoding="utf-8")
    pt_w, pt_h = (float(x) for x in re.search(r'<svg width="([\d.]+)pt" height="([\d.]+)pt"', svg).groups())
    assert abs(width - 2 * pt_w) <= 2 and abs(height - 2 * pt_h) <= 2
