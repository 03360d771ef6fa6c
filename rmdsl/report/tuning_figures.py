"""Figures of a hyperparameter search (``rmc tune --report``), from plain numbers, in the report's style.

Three figures, each built on :class:`matplotlib.figure.Figure` directly (no
pyplot state) and saved by :func:`rmdsl.report.figures.save_figure`:

* :func:`plot_history` — the optimisation history: each trial's value by
  trial number (complete trials as dots, pruned ones as crosses at their
  last reported value), and the best value so far as a step line;
* :func:`plot_importances` — parameter importances as horizontal bars;
* :func:`plot_intermediate` — every trial's reported values against
  environment steps (pruned trials dashed, ending where they were stopped).

The search itself (Optuna) lives in :mod:`rmdsl.tune`, which computes the
numbers; this module only draws them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter, MaxNLocator

from rmdsl.report.figures import colours

__all__ = ["TrialPoint", "plot_history", "plot_importances", "plot_intermediate"]


@dataclass(frozen=True)
class TrialPoint:
    """One trial of the history.

    Attributes:
        number: The trial.
        state: ``complete`` or ``pruned`` (other states are not drawn).
        value: Its value (pruned: its last reported value).
        steps: The steps of its reported values.
        values: Those values.
    """

    number: int
    state: str
    value: float | None
    steps: Sequence[int] = ()
    values: Sequence[float] = ()


def plot_history(points: Sequence[TrialPoint], *, maximize: bool, ylabel: str, title: str) -> Figure:
    """The optimisation history (see the module docstring)."""
    fig = Figure(figsize=(8, 4.5), dpi=120)
    ax = fig.add_subplot()
    done = [p for p in points if p.state == "complete" and p.value is not None]
    pruned = [p for p in points if p.state == "pruned" and p.value is not None]
    if done:
        ax.scatter([p.number for p in done], [p.value for p in done], color="#1f77b4", zorder=3, label="complete")
        best, xs, ys = None, [], []
        for p in sorted(done, key=lambda p: p.number):
            if best is None or (p.value > best if maximize else p.value < best):
                best = p.value
            xs.append(p.number)
            ys.append(best)
        ax.step(xs, ys, where="post", color="#d62728", linewidth=1.6, label="best so far")
    if pruned:
        ax.scatter([p.number for p in pruned], [p.value for p in pruned], marker="x", color="#7f7f7f", zorder=3,
                   label="pruned (last reported value)")
    ax.set_title(title)
    ax.set_xlabel("trial")
    ax.set_ylabel(ylabel)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    if done or pruned:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no finished trials yet", transform=ax.transAxes, ha="center", va="center", color="0.4")
    fig.tight_layout()
    return fig


def plot_importances(importances: Mapping[str, float], *, title: str) -> Figure:
    """Parameter importances (fractions summing to 1), the most important on top."""
    items = sorted(importances.items(), key=lambda kv: kv[1])
    fig = Figure(figsize=(7, 1.2 + 0.45 * max(1, len(items))), dpi=120)
    ax = fig.add_subplot()
    if items:
        ax.barh([k for k, _ in items], [v for _, v in items], color="#1f77b4")
        for y, (_, v) in enumerate(items):
            ax.text(v, y, f" {v:.2f}", va="center", fontsize=8)
        ax.set_xlim(0, max(1.0, max(v for _, v in items) * 1.15))
    else:
        ax.text(0.5, 0.5, "too few complete trials", transform=ax.transAxes, ha="center", va="center", color="0.4")
    ax.set_title(title)
    ax.set_xlabel("importance (share of the objective's variance)")
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    return fig


def plot_intermediate(points: Sequence[TrialPoint], *, ylabel: str, title: str) -> Figure:
    """Every trial's reported values against steps, coloured by trial; pruned trials dashed."""
    fig = Figure(figsize=(10, 4.8), dpi=120)
    ax = fig.add_subplot()
    drawn = [p for p in points if len(p.steps)]
    palette = colours(str(p.number) for p in drawn)
    for p in sorted(drawn, key=lambda p: p.number):
        ax.plot(p.steps, p.values, color=palette[str(p.number)], linewidth=1.4,
                linestyle="--" if p.state == "pruned" else "-", marker="." if len(p.steps) < 30 else None,
                label=f"trial {p.number}" + (" (pruned)" if p.state == "pruned" else ""))
    ax.set_title(title)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  ncol=1 if len(drawn) <= 20 else 2)
    else:
        ax.text(0.5, 0.5, "no evaluations yet", transform=ax.transAxes, ha="center", va="center", color="0.4")
    fig.tight_layout()
    return fig
