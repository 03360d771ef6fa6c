"""Learning curves as the reference data was made, and the reference CSV format.

The measure (``examples/reference/README.md``): per seed, at each point of a
step grid, the mean return of the last ``window`` (100) finished episodes
logged at or before that step; then the mean, min and max across seeds.
Episodes cut short by a resume (``interrupted`` rows) are not finished ones.

Partial runs: a seed contributes to a grid point only when it reached that
step (its log or a checkpoint got there) and had finished an episode by
then. The ``seeds`` column counts the seeds a point is computed over, as in
the reference CSV (where it is 20 throughout); a point no seed reached is
left out.

The CSV format, shared with the reference data: columns ``task, method,
step, seeds, mean_return, min_return, max_return``; methods may be written in
the original code's order (``hrm-ddpg``) and are normalised by
:func:`rmdsl.runs.names.parse_method`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rmdsl.errors import RmdslError
from rmdsl.fileio import write_text
from rmdsl.runs.names import parse_method
from rmdsl.report.runs import Episodes, Run
from rmdsl.report.stats import DEFAULT_REPS, iqm, stratified_bootstrap_ci

__all__ = [
    "CURVE_COLUMNS",
    "DEFAULT_WINDOW",
    "Curve",
    "default_grid_step",
    "group_curves",
    "read_reference",
    "seed_curve",
    "step_grid",
    "write_curves_csv",
]

#: The most points of a task's step grid (the default grid has at most 300).
MAX_GRID_POINTS = 10_000
CURVE_COLUMNS = ("task", "method", "step", "seeds", "mean_return", "min_return", "max_return")
DEFAULT_WINDOW = 100
#: The reference grid: 10k steps up to 3M, 300 points; a default grid has at most this many.
MAX_DEFAULT_POINTS = 300
#: Largest reference CSV read (the shipped one is 150 kB).
MAX_REFERENCE_BYTES = 64 << 20


@dataclass
class Curve:
    """One method's learning curve on one task.

    Attributes:
        task: Task label.
        method: Method label.
        step: Grid steps with at least one seed (ascending).
        seeds: Seeds each point is computed over.
        mean, low, high: Across seeds: mean, min and max (for a reference
            curve: as its CSV gives them).
        per_seed: Ours only: ``(runs, len(step))`` values, NaN where a seed
            did not reach a point.
        iqm, iqm_low, iqm_high: With :meth:`add_iqm`: the interquartile mean
            and its 95% bootstrap interval at each point.
    """

    task: str
    method: str
    step: np.ndarray
    seeds: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    per_seed: np.ndarray | None = None
    runs: list[Run] = field(default_factory=list)
    iqm: np.ndarray | None = None
    iqm_low: np.ndarray | None = None
    iqm_high: np.ndarray | None = None

    @property
    def common(self) -> np.ndarray:
        """Mask of the points every seed with data reached (all of a reference curve's)."""
        if self.per_seed is None:
            return np.ones(len(self.step), dtype=bool)
        with_data = ~np.isnan(self.per_seed).all(axis=1)
        return ~np.isnan(self.per_seed[with_data]).any(axis=0)

    def add_iqm(self, reps: int = DEFAULT_REPS, seed: int = 0) -> None:
        """Computes :attr:`iqm` and its interval at every point, over the seeds present there."""
        if self.per_seed is None:
            raise ValueError("a reference curve has no per-seed values")
        n = len(self.step)
        self.iqm, self.iqm_low, self.iqm_high = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
        present = ~np.isnan(self.per_seed)
        # Points with the same seeds present are bootstrapped together (one resampling for all of them).
        patterns: dict[bytes, list[int]] = {}
        for j in range(n):
            patterns.setdefault(present[:, j].tobytes(), []).append(j)
        for cols in patterns.values():
            rows = present[:, cols[0]]
            values = self.per_seed[np.ix_(rows, cols)]
            point, lo, hi = stratified_bootstrap_ci([values], iqm, reps=reps, seed=seed)
            self.iqm[cols], self.iqm_low[cols], self.iqm_high[cols] = point, lo, hi

    def stat(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(centre, band low, band high)``: mean with min–max, or IQM with its interval."""
        if name == "iqm":
            if self.iqm is None:
                self.add_iqm()
            return self.iqm, self.iqm_low, self.iqm_high
        return self.mean, self.low, self.high


def default_grid_step(max_steps: int) -> int:
    """The smallest of 1, 2, 5, 10, 20, 50, ... giving at most 300 points up to ``max_steps`` (10000 for 3M)."""
    target = max(1, math.ceil(max_steps / MAX_DEFAULT_POINTS))
    scale = 1
    while True:
        for m in (1, 2, 5):
            if m * scale >= target:
                return m * scale
        scale *= 10


def step_grid(max_steps: int, step: int) -> np.ndarray:
    """``step, 2·step, ...`` up to ``max_steps`` (the reference grid starts at its first step, not 0)."""
    return np.arange(step, max_steps + 1, step, dtype=np.int64)


def seed_curve(episodes: Episodes, reached: int, grid: np.ndarray, window: int = DEFAULT_WINDOW) -> np.ndarray:
    """One seed's curve: at each grid step, the mean return of its last ``window`` finished episodes.

    Args:
        episodes: The seed's finished episodes.
        reached: How far the seed got; later grid points are NaN.
        grid: The grid steps.
        window: Episodes averaged.

    Returns:
        One value per grid point; NaN where the seed had not reached the
        step or had finished no episode by then.
    """
    n = np.searchsorted(episodes.step, grid, side="right")  # finished episodes logged at or before each step
    first = np.maximum(n - window, 0)
    cumulative = np.concatenate([[0.0], np.cumsum(episodes.ret)])
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (cumulative[n] - cumulative[first]) / (n - first)
    out[(n == 0) | (grid > reached)] = np.nan
    return out


def final_window_mean(values: np.ndarray, episodes: Episodes, at: int, window: int = DEFAULT_WINDOW) -> float:
    """The mean of ``values`` (a per-episode column) over the last ``window`` finished episodes at step ``at``."""
    n = int(np.searchsorted(episodes.step, at, side="right"))
    chunk = values[max(0, n - window) : n]
    return float(np.mean(chunk)) if len(chunk) else math.nan


def group_curves(runs: Iterable[Run], grid_step: int | None = None, window: int = DEFAULT_WINDOW) -> dict[str, dict[str, Curve]]:
    """Our curves: ``{task: {method: Curve}}``, one grid per task.

    Args:
        runs: The runs (any number of tasks, methods and seeds).
        grid_step: Grid spacing; ``None``: :func:`default_grid_step` of the
            task's longest configured run.
        window: Episodes averaged per point.

    Raises:
        RmdslError: ``grid_step`` exceeds a task's longest run (no grid point).
    """
    by_task: dict[str, dict[str, list[Run]]] = {}
    for r in runs:
        by_task.setdefault(r.task, {}).setdefault(r.method, []).append(r)
    out: dict[str, dict[str, Curve]] = {}
    for task in sorted(by_task):
        methods = by_task[task]
        longest = max(r.total_steps for group in methods.values() for r in group)
        step = grid_step or default_grid_step(longest)
        if longest // step > MAX_GRID_POINTS:
            # 3M grid points for --grid 1 on a 3M-step run: a 143 MB figure, and --stat iqm out of memory.
            smallest = -(-longest // MAX_GRID_POINTS)
            raise RmdslError(f"--grid {grid_step} gives {longest // step:,} points for {task} ({longest:,} steps); "
                             f"at most {MAX_GRID_POINTS:,}: use --grid {smallest} or more")
        grid = step_grid(longest, step)
        if not len(grid):
            raise RmdslError(f"--grid {grid_step} leaves no grid point for {task}: its runs are configured for {longest:,} steps")
        out[task] = {}
        for method in sorted(methods):
            group = sorted(methods[method], key=lambda r: (r.seed, str(r.path)))
            values = np.vstack([seed_curve(r.episodes, r.steps_done, grid, window) for r in group])
            count = (~np.isnan(values)).sum(axis=0)
            keep = count > 0
            kept = values[:, keep]
            with np.errstate(all="ignore"):
                mean, low, high = np.nanmean(kept, 0), np.nanmin(kept, 0), np.nanmax(kept, 0)
            out[task][method] = Curve(task, method, grid[keep], count[keep], mean, low, high, per_seed=kept, runs=group)
    return out


def curves_csv_text(curves: Iterable[Curve]) -> str:
    """The curves in the reference CSV's columns (values rounded to 4 decimals)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CURVE_COLUMNS)
    for c in curves:
        for j in range(len(c.step)):
            writer.writerow([c.task, c.method, int(c.step[j]), int(c.seeds[j]), *(_num(v[j]) for v in (c.mean, c.low, c.high))])
    return buf.getvalue()


def write_curves_csv(path: str | Path, curves: Iterable[Curve]) -> Path:
    """Writes :func:`curves_csv_text` to ``path`` (atomically)."""
    return write_text(path, curves_csv_text(curves))


def read_reference(path: str | Path) -> dict[str, dict[str, Curve]]:
    """Reference curves from a CSV in the format above: ``{task: {method label: Curve}}``.

    Raises:
        RmdslError: The file is missing, not UTF-8 CSV, lacks a column, or has
            a row with a bad method, step or number (naming the file and line).
    """
    path = Path(path)
    if not path.is_file():
        raise RmdslError(f"--reference {path}: no such file")
    try:
        if path.stat().st_size > MAX_REFERENCE_BYTES:
            raise RmdslError(f"{path}: larger than {MAX_REFERENCE_BYTES >> 20} MiB; not a reference CSV")
        text = path.read_text(encoding="utf-8")
    except (OSError, ValueError) as exc:
        raise RmdslError(f"{path}: unreadable ({exc})") from None
    try:
        reader = csv.reader(io.StringIO(text, newline=""))
        header = next(reader, None)
        if header is None:
            raise RmdslError(f"{path}:1: empty; expected the columns {', '.join(CURVE_COLUMNS)}")
        header = [h.strip() for h in header]
        missing = [c for c in CURVE_COLUMNS if c not in header]
        if missing:
            raise RmdslError(
                f"{path}:1: missing column(s) {', '.join(missing)}; a reference CSV has the columns {', '.join(CURVE_COLUMNS)}"
            )
        at = {c: header.index(c) for c in CURVE_COLUMNS}
        points: dict[tuple[str, str], list[tuple[int, int, float, float, float]]] = {}
        for cells in reader:
            line = reader.line_num
            if not cells or all(not c.strip() for c in cells):
                continue
            if len(cells) != len(header):
                raise RmdslError(f"{path}:{line}: {len(cells)} cells, the header has {len(header)}")
            try:
                method = parse_method(cells[at["method"]]).label
            except RmdslError as exc:
                raise RmdslError(f"{path}:{line}: {exc}") from None
            task = cells[at["task"]].strip()
            if not task:
                raise RmdslError(f"{path}:{line}: empty task")
            step = _count(cells[at["step"]], path, line, "step")
            seeds = _count(cells[at["seeds"]], path, line, "seeds")
            mean, low, high = (_finite(cells[at[c]], path, line, c) for c in ("mean_return", "min_return", "max_return"))
            if not low <= mean <= high:
                raise RmdslError(f"{path}:{line}: min_return {low:g}, mean_return {mean:g} and max_return {high:g} "
                                 "are not in order (min <= mean <= max)")
            points.setdefault((task, method), []).append((step, seeds, mean, low, high))
    except csv.Error as exc:
        raise RmdslError(f"{path}:{reader.line_num}: not CSV ({exc})") from None
    if not points:
        raise RmdslError(f"{path}: no rows")
    out: dict[str, dict[str, Curve]] = {}
    for (task, method), rows in points.items():
        rows.sort()
        steps = [r[0] for r in rows]
        if len(set(steps)) != len(steps):
            raise RmdslError(f"{path}: {task} {method} has two rows for one step")
        s, n, m, lo, hi = (np.array(col) for col in zip(*rows))
        out.setdefault(task, {})[method] = Curve(task, method, s.astype(np.int64), n.astype(np.int64), m, lo, hi)
    return out


def merge_references(paths: Sequence[str | Path]) -> dict[str, dict[str, Curve]]:
    """Reads several reference CSVs; a (task, method) given by two of them is an error."""
    out: dict[str, dict[str, Curve]] = {}
    seen: dict[tuple[str, str], Path] = {}
    for p in paths:
        for task, methods in read_reference(p).items():
            for method, c in methods.items():
                if (task, method) in seen:
                    raise RmdslError(f"{p}: {task} {method} is also in {seen[task, method]}; give each curve once")
                seen[task, method] = Path(p)
                out.setdefault(task, {})[method] = c
    return out


def _num(x: float) -> str:
    return "" if math.isnan(x) else repr(round(float(x), 4))


def _count(text: str, path: Path, line: int, column: str) -> int:
    value = _finite(text, path, line, column)
    if value != int(value) or value < 0:
        raise RmdslError(f"{path}:{line}: {column} {text!r} is not a whole number >= 0")
    return int(value)


def _finite(text: str, path: Path, line: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise RmdslError(f"{path}:{line}: {column} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise RmdslError(f"{path}:{line}: {column} {text!r} is not a finite number")
    return value
