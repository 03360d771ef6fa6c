"""Jupyter rich display: machines and compiled tasks show as their diagram.

IPython calls ``_repr_svg_`` on the value a cell returns and shows the SVG, or
the text ``repr`` when it returns ``None``; these tests call it the same way.
"""

from __future__ import annotations

import pytest

import rmdsl
from rmdsl.automaton import machine as machine_module
from rmdsl.render import graphviz_render, have_dot, to_dot

needs_dot = pytest.mark.skipif(not have_dot(), reason="Graphviz 'dot' is not installed")


def _is_svg_document(text: str) -> bool:
    head = text.lstrip()
    return head.startswith("<?xml") or head.startswith("<svg")


@pytest.fixture(scope="module")
def task():
    return rmdsl.parse_and_compile(
        'task shown\nenv "HalfCheetah-v5"\nprop a = x >= 1\nprop b = x <= -1\nspec a then b\nreward complete 10\n'
    )


@needs_dot
def test_a_compiled_machine_displays_as_svg():
    m = rmdsl.compile_formula("F(a & X F b) & G !c")
    svg = m._repr_svg_()
    assert _is_svg_document(svg) and "<svg" in svg and svg.rstrip().endswith("</svg>")
    # The diagram of this machine: every state and an edge label, as Graphviz drew them.
    for u in m.states:
        assert f">{m.state_label(u)}<" in svg
    assert "b &amp; !c / 1" in svg


@needs_dot
def test_a_compiled_task_displays_as_its_machine(task):
    svg = task._repr_svg_()
    assert _is_svg_document(svg)
    assert svg == task.machine._repr_svg_()
    assert "a / 0" in svg and "b / 10" in svg


def test_without_dot_the_display_falls_back_to_text(monkeypatch, task):
    monkeypatch.setattr(graphviz_render, "_find_dot", lambda: None)
    assert task.machine._repr_svg_() is None  # IPython then shows repr()
    assert task._repr_svg_() is None
    assert repr(task.machine).startswith("RewardMachine(")


def test_a_failing_dot_does_not_raise_in_a_notebook(monkeypatch, task):
    def broken(text, fmt):
        raise rmdsl.RmdslError("Graphviz 'dot' failed")

    monkeypatch.setattr(graphviz_render, "_run_dot", broken)
    assert task._repr_svg_() is None


def test_the_hook_is_what_draws(task):
    # The automaton layer only calls the installed renderer: without one, no diagram;
    # `import rmdsl` (through rmdsl.render) installed one.
    seen = []

    def renderer(m):
        seen.append(m)
        return "<svg>" + to_dot(m) + "</svg>"

    previous = machine_module.set_display_renderer(renderer)
    try:
        assert previous is not None
        assert task._repr_svg_() == "<svg>" + to_dot(task.machine) + "</svg>"
        assert seen == [task.machine]
        machine_module.set_display_renderer(None)
        assert task.machine._repr_svg_() is None
    finally:
        machine_module.set_display_renderer(previous)
    assert machine_module.set_display_renderer(previous) is previous


@needs_dot
def test_ipython_formats_a_machine_as_svg(task):
    formatters = pytest.importorskip("IPython.core.formatters")
    data, _ = formatters.DisplayFormatter().format(task.machine)
    assert _is_svg_document(data["image/svg+xml"])
    assert data["text/plain"] == repr(task.machine)
