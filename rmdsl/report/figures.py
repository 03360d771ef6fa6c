"""Learning-curve figures in the study's style (matplotlib, no pyplot state).

One figure per task: each of our methods as a solid line (the mean across
seeds with a min–max band, or the IQM with its 95% bootstrap interval) and
each reference curve dashed, in the colour of our method of the same label
(with a lighter band when we have that method: bands of references we do
not compare with would only cover ours). The legend sits to the right of the
axes, where it hides no curve. Colours are fixed per method label across all of a
report's figures. Figures are built on :class:`matplotlib.figure.Figure`
directly, so nothing here touches the global backend or pyplot's figure list.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter

from rmdsl.fileio import write_bytes
from rmdsl.report.curves import Curve

__all__ = ["REFERENCE_PREFIX", "colours", "plot_task", "save_figure"]

REFERENCE_PREFIX = "reference "
#: matplotlib's tab10 and then tab20's light shades: distinguishable and colour-blind-aware first.
_PALETTE = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
    "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#c7c7c7", "#dbdb8d", "#9edae5",
)
_STAT_WORDS = {"mean": ("mean", "min–max across seeds"), "iqm": ("IQM", "95% bootstrap CI")}


def colours(methods: Iterable[str]) -> dict[str, str]:
    """A colour per method label (sorted order, so every figure of a report agrees)."""
    return {m: _PALETTE[k % len(_PALETTE)] for k, m in enumerate(sorted(set(methods)))}


def plot_task(
    task: str,
    ours: Mapping[str, Curve],
    reference: Mapping[str, Curve] | None = None,
    *,
    stat: str = "mean",
    window: int = 100,
    palette: Mapping[str, str] | None = None,
) -> Figure:
    """The learning-curve figure of one task.

    Args:
        task: The task label (the title).
        ours: Our curves by method label.
        reference: Reference curves by method label, drawn dashed up to our
            curves' last step (beyond it they would squash ours).
        stat: ``"mean"`` (band: min–max across seeds) or ``"iqm"`` (band: 95% CI).
        window: Episodes per point (for the axis label).
        palette: Colours by method label (default: :func:`colours` of these methods).

    Returns:
        The figure; its one axes holds a line per curve, labelled
        ``METHOD (N seeds)`` (``, K incomplete`` added when some runs have not
        reached their steps) for ours and ``reference METHOD (N seeds)`` for the others.
    """
    reference = reference or {}
    palette = dict(palette or colours([*ours, *reference]))
    centre_word, band_word = _STAT_WORDS[stat]
    fig = Figure(figsize=(10, 4.8), dpi=120)
    ax = fig.add_subplot()
    last = max((int(c.step[-1]) for c in ours.values() if len(c.step)), default=None)
    fewer = False
    for method in sorted(ours):
        c = ours[method]
        if not len(c.step):
            continue
        centre, lo, hi = c.stat(stat)
        seeds = len(c.runs)
        unfinished = sum(not r.complete for r in c.runs)
        label = f"{method} ({seeds} seed{'s' if seeds != 1 else ''}" + (f", {unfinished} incomplete)" if unfinished else ")")
        common = c.common
        if not common.all():
            # Where some seeds have no point yet (or any more) the statistic is over fewer seeds, and it jumps
            # where a seed ends: drawn thin and dotted, the solid line only where every seed counts.
            ax.plot(c.step, centre, color=palette[method], linewidth=1.0, linestyle=":")
            fewer = True
        ax.plot(c.step[common], centre[common], color=palette[method], linewidth=1.8, label=label)
        ax.fill_between(c.step, lo, hi, color=palette[method], alpha=0.2, linewidth=0)
    reference_band = False
    for method in sorted(reference):
        c = reference[method]
        keep = c.step <= last if last is not None else np.ones(len(c.step), dtype=bool)
        if not keep.any():
            continue
        ax.plot(c.step[keep], c.mean[keep], color=palette[method], linestyle="--", linewidth=1.4,
                label=f"{REFERENCE_PREFIX}{method} ({int(c.seeds[keep].max())} seeds)")
        if method in ours:
            ax.fill_between(c.step[keep], c.low[keep], c.high[keep], color=palette[method], alpha=0.08, linewidth=0)
            reference_band = True
    ax.set_title(task)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"return (per seed: mean of last {window} episodes)")
    ax.grid(alpha=0.3)
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 300k, 3M
    drawn_reference = any(line.get_label().startswith(REFERENCE_PREFIX) for line in ax.get_lines())
    header = (f"solid: ours ({centre_word},\nband {band_word})" + ("\ndotted: fewer seeds there" if fewer else "")
              + ("\ndashed: reference" if drawn_reference else "")
              + ("\nfaint band: reference min–max" if reference_band else ""))
    if ax.get_lines():
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  title=header, title_fontsize=7)
    else:  # runs without a finished episode yet: say so (an empty legend only made matplotlib warn)
        ax.text(0.5, 0.5, "no finished episodes yet", transform=ax.transAxes, ha="center", va="center", color="0.4")
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, stem: str | Path) -> list[Path]:
    """Writes ``STEM.png`` and ``STEM.svg`` (each atomically); returns their paths."""
    out = []
    for fmt in ("png", "svg"):
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt)
        out.append(write_bytes(Path(f"{stem}.{fmt}"), buf.getvalue()))
    return out
