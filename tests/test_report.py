"""``rmc report``: curves, summary and curves.csv against a direct computation from the episodes.csv files.

The synthetic run directories are written with :class:`RunDir`'s public
writers (``create``, ``append_row``) and a checkpoint ``state.json`` saying
how far each run got, as ``rmc train`` leaves them. The expected numbers are
computed here from the CSV files with the csv module, the way the reference
data's README defines them, independently of :mod:`rmdsl.report`.
"""

from __future__ import annotations

import csv
import json
from collections import deque
from pathlib import Path

import numpy as np
import pytest
import yaml

from rmdsl.cli import main
from rmdsl.runs.config import make_config
from rmdsl.runs.run_dir import RunDir
from rmdsl.report.build import build_report

TASK = "rmdsl/Point1D-Task1-v0"
TASK_LABEL = "Point1D-Task1-v0"
TOTAL = 5000
GRID = 250
HEADER = ["step", "episode", "return", "length", "completions", "terminated", "interrupted", "steps_per_s", "visits_u0", "visits_u1"]


def make_run(path: Path, *, method="crm", algo="sac", seed=0, total=TOTAL, reached=TOTAL, slope=0.01, base=10.0,
             resume_at=None, speeds=(200.0, 100.0), null_algo=False, rng=None, task=TASK, backend="sb3") -> None:
    """A run directory whose episodes end at random steps up to ``reached``; returns grow with ``slope``."""
    rng = rng or np.random.default_rng(seed + 17 * len(method))
    cfg = make_config({"task": task, "algo": algo, "method": method, "seed": seed, "total_steps": total, "progress": False,
                       "backend": backend})
    run = RunDir(path)
    run.create(cfg.to_yaml(), "spec forever(at_b then at_a)\n", seed)
    if null_algo:  # as a config written with algo left to its default
        data = yaml.safe_load((path / "config.yaml").read_text())
        data["algo"] = None
        (path / "config.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    step, episode = 0, 0
    while True:
        length = int(rng.integers(20, 80))
        if step + length > reached:
            break
        if resume_at is not None and step < resume_at < step + length:
            # Killed after the checkpoint at resume_at; the episode running there is cut short.
            episode += 1
            run.append_row("episodes.csv", row(resume_at, episode, -1e6, 7, speeds[0], interrupted=True))
            step = resume_at
            continue
        step += length
        episode += 1
        speed = speeds[0] if resume_at is None or step <= resume_at else speeds[1]
        ret = base + slope * step + float(rng.normal(0, 2))
        run.append_row("episodes.csv", row(step, episode, ret, int(rng.integers(0, 4)), speed))
    ckpt = path / "checkpoints" / f"step-{reached:09d}"
    ckpt.mkdir(parents=True)
    (ckpt / "state.json").write_text(json.dumps({"step": reached, "episodes": episode, "in_progress": []}))


def row(step, episode, ret, completions, speed, interrupted=False) -> dict:
    return {"step": step, "episode": episode, "return": round(ret, 4), "length": 50, "completions": completions,
            "terminated": 0, "interrupted": int(interrupted), "steps_per_s": speed, "visits_u0": 1, "visits_u1": 1}


# -- the direct computation ------------------------------------------------------


def direct_rows(run: Path) -> list[dict]:
    with (run / "episodes.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def direct_reached(run: Path) -> int:
    states = [json.loads(p.read_text())["step"] for p in run.glob("checkpoints/step-*/state.json")]
    rows = direct_rows(run)
    return max([int(rows[-1]["step"]) if rows else 0, *states])


def direct_value(run: Path, step: int, column: str = "return", window: int = 100) -> float | None:
    """Mean of ``column`` over the last ``window`` finished episodes logged at or before ``step``."""
    if direct_reached(run) < step:
        return None
    last: deque[float] = deque(maxlen=window)
    for r in direct_rows(run):
        if int(r["step"]) <= step and r["interrupted"] != "1":
            last.append(float(r[column]))
    return sum(last) / len(last) if last else None


def direct_curves(runs: dict[str, list[Path]], grid: list[int]) -> dict[tuple[str, int], tuple[int, float, float, float]]:
    out = {}
    for method, paths in runs.items():
        for g in grid:
            vals = [v for v in (direct_value(p, g) for p in paths) if v is not None]
            if vals:
                out[method, g] = (len(vals), sum(vals) / len(vals), min(vals), max(vals))
    return out


def read_csv(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


# -- a small sweep, written once -------------------------------------------------


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    runs = {"sac-crm": [], "sac-cross": []}
    for seed in range(4):  # four seeds: the IQM drops one at each end
        p = root / "a" / f"crm-{seed}"  # not the sweep layout: the report reads configs
        make_run(p, method="crm", seed=seed, slope=0.01, resume_at=2500 if seed == 1 else None)
        runs["sac-crm"].append(p)
    for seed in range(3):
        p = root / "b" / "deeper" / f"s{seed}"
        make_run(p, method="cross", seed=seed, slope=0.004)
        runs["sac-cross"].append(p)
    return root, runs


def test_curves_csv_matches_the_direct_computation(sweep, tmp_path, capsys):
    root, runs = sweep
    out = tmp_path / "rep"
    assert main(["report", str(root), "-o", str(out), "--grid", str(GRID)]) == 0
    printed = capsys.readouterr().out
    assert "7 runs, 1 task(s), 2 method(s)" in printed and "incomplete" not in printed
    rows = read_csv(out / "curves.csv")
    assert list(rows[0]) == ["task", "method", "step", "seeds", "mean_return", "min_return", "max_return"]
    expected = direct_curves(runs, list(range(GRID, TOTAL + 1, GRID)))
    got = {(r["method"], int(r["step"])): (int(r["seeds"]), float(r["mean_return"]), float(r["min_return"]), float(r["max_return"])) for r in rows}
    assert set(got) == set(expected)
    for key, (n, mean, lo, hi) in expected.items():
        assert got[key][0] == n
        assert got[key][1:] == pytest.approx((mean, lo, hi), abs=1e-3)
        assert {r["task"] for r in rows} == {TASK_LABEL}
    # The interrupted rows (return -1e6) were left out: nothing near them.
    assert min(v[2] for v in got.values()) > -100
    for name in ("summary.md", "summary.csv", f"{TASK_LABEL}.png", f"{TASK_LABEL}.svg"):
        assert (out / name).stat().st_size > 0


def test_summary_numbers_match_the_direct_computation(sweep, tmp_path):
    root, runs = sweep
    out = tmp_path / "rep"
    assert main(["report", str(root), "-o", str(out), "--grid", str(GRID)]) == 0
    summary = {r["method"]: r for r in read_csv(out / "summary.csv")}
    assert set(summary) == {"sac-crm", "sac-cross"}
    grid = list(range(GRID, TOTAL + 1, GRID))
    curves = direct_curves(runs, grid)
    finals = {m: [direct_value(p, TOTAL) for p in paths] for m, paths in runs.items()}
    best = max(np.mean(v) for v in finals.values())
    for method, values in finals.items():
        s = summary[method]
        assert int(s["seeds"]) == int(s["runs"]) == len(values) and s["incomplete"] == "0"
        assert int(s["final_step"]) == TOTAL
        assert float(s["final_mean"]) == pytest.approx(np.mean(values), abs=1e-3)
        assert float(s["final_min"]) == pytest.approx(min(values), abs=1e-3)
        assert float(s["final_max"]) == pytest.approx(max(values), abs=1e-3)
        middle = sorted(values)[len(values) // 4 : len(values) - len(values) // 4]
        assert float(s["final_iqm"]) == pytest.approx(np.mean(middle), abs=1e-3)
        assert float(s["final_iqm_low"]) <= float(s["final_iqm"]) <= float(s["final_iqm_high"])
        for frac, col in ((0.5, "steps_to_50"), (0.9, "steps_to_90")):
            hit = [g for g in grid if (method, g) in curves and curves[method, g][1] >= frac * best]
            assert (int(s[col]) if s[col] else None) == (hit[0] if hit else None), (method, col)
        comps = [direct_value(p, TOTAL, "completions") for p in runs[method]]
        assert float(s["completions_per_episode"]) == pytest.approx(np.mean(comps), abs=1e-3)
    # Wall-clock time by construction: 200 steps/s, and for the resumed seed 200 up to the
    # checkpoint at 2500 and 100 after it (its time after the checkpoint before the kill is redone work).
    def hours(p: Path, resumed: bool) -> float:
        last = int(direct_rows(p)[-1]["step"])
        return (2500 / 200 + (last - 2500) / 100) / 3600 if resumed else last / 200 / 3600
    expected = np.mean([hours(p, k == 1) for k, p in enumerate(runs["sac-crm"])])
    assert float(summary["sac-crm"]["hours"]) == pytest.approx(expected, rel=1e-3)
    assert summary["sac-crm"]["steps_to_90"] and summary["sac-cross"]["steps_to_90"] == ""  # cross never gets there
    md = (out / "summary.md").read_text()
    assert f"![{TASK_LABEL}]({TASK_LABEL}.png)" in md and "| sac-crm | 4 |" in md


def test_iqm_curves_and_figure_bands(sweep, tmp_path):
    root, runs = sweep
    rep = build_report(root, tmp_path / "rep", stat="iqm", grid_step=GRID, reps=300)
    c = rep.curves[TASK_LABEL]["sac-crm"]
    for j, g in enumerate(c.step):
        vals = sorted(v for v in (direct_value(p, int(g)) for p in runs["sac-crm"]) if v is not None)
        k = len(vals) // 4
        assert c.iqm[j] == pytest.approx(np.mean(vals[k : len(vals) - k]), abs=1e-9)
        assert c.iqm_low[j] <= c.iqm[j] + 1e-9 and c.iqm[j] <= c.iqm_high[j] + 1e-9
    iqm_rows = read_csv(tmp_path / "rep" / "curves_iqm.csv")
    assert len(iqm_rows) == sum(len(x.step) for x in rep.curves[TASK_LABEL].values())
    ax = rep.figures[TASK_LABEL].axes[0]
    line = next(ln for ln in ax.get_lines() if ln.get_label().startswith("sac-crm"))
    np.testing.assert_allclose(line.get_ydata(), c.iqm)


def test_the_all_tasks_table_is_the_iqm_of_normalised_final_returns(tmp_path):
    root = tmp_path / "sweep"
    finals: dict[tuple[str, str], list[float]] = {}
    for task, label, base in ((TASK, TASK_LABEL, 10.0), ("rmdsl/Point1D-Task4-v0", "Point1D-Task4-v0", 100.0)):
        for method, slope, seeds in (("crm", 0.01, 4), ("cross", 0.004, 3)):
            for seed in range(seeds):
                p = root / label / method / str(seed)
                make_run(p, task=task, method=method, seed=seed, slope=slope, base=base)
                finals.setdefault((label, method), []).append(direct_value(p, TOTAL))
    rep = build_report(root, tmp_path / "rep", stat="iqm", grid_step=GRID, reps=500)
    tasks, rows = rep.aggregate
    assert tasks == ["Point1D-Task1-v0", "Point1D-Task4-v0"]
    best = {t: max(brute_iqm(finals[t, m]) for m in ("crm", "cross")) for t in tasks}
    for r in rows:
        m = r.method.split("-")[1]
        pooled = [v / best[t] for t in tasks for v in finals[t, m]]
        assert (r.tasks, r.runs) == (2, len(pooled))
        assert r.iqm == pytest.approx(brute_iqm(pooled), abs=1e-6)
        assert r.low <= r.iqm <= r.high
    assert [r.method for r in rows] == ["sac-crm", "sac-cross"]
    assert "## All tasks" in (tmp_path / "rep" / "summary.md").read_text()


def brute_iqm(xs: list[float]) -> float:
    n = len(xs)
    middle = sorted(xs)[n // 4 : n - n // 4]
    return sum(middle) / len(middle)


def test_partial_runs_are_flagged_and_curves_stop_where_the_data_does(tmp_path, capsys):
    root = tmp_path / "sweep"
    paths = []
    for seed, reached in enumerate((TOTAL, TOTAL, 3000)):
        p = root / TASK_LABEL / "sac-crm" / f"seed{seed}"
        make_run(p, seed=seed, reached=reached)
        paths.append(p)
    started = root / TASK_LABEL / "sac-crm" / "seed3"  # started, no episode finished yet
    RunDir(started).create(make_config({"task": TASK, "algo": "sac", "seed": 3, "total_steps": TOTAL}).to_yaml(), "x", 3)
    out = tmp_path / "rep"
    assert main(["report", str(root), "-o", str(out), "--grid", str(GRID)]) == 0
    captured = capsys.readouterr()
    assert "incomplete: 2 run(s)" in captured.out
    assert f"{paths[2]}: 3,000 of 5,000 steps" in captured.out and f"{started}: 0 of 5,000 steps" in captured.out
    assert "no finished episode" in captured.err
    rows = [r for r in read_csv(out / "curves.csv") if r["method"] == "sac-crm"]
    seeds = {int(r["step"]): int(r["seeds"]) for r in rows}
    assert all(seeds[g] == 3 for g in seeds if g <= 3000) and all(seeds[g] == 2 for g in seeds if g > 3000)
    assert max(seeds) == TOTAL
    s = read_csv(out / "summary.csv")[0]
    assert s["runs"] == "4" and s["seeds"] == "3" and s["incomplete"] == "2" and s["final_step"] == "3000"
    values = [direct_value(p, 3000) for p in paths]
    assert float(s["final_mean"]) == pytest.approx(np.mean(values), abs=1e-3)
    md = (out / "summary.md").read_text()
    assert "## Incomplete: 2 runs" in md and "3,000 of 5,000 steps" in md


def test_reference_overlay_is_dashed_in_the_colour_of_our_method(tmp_path):
    root = tmp_path / "sweep"
    for seed in range(2):
        make_run(root / f"h{seed}", method="hrm", algo="ddpg", seed=seed, null_algo=True)  # algo null means ddpg for HRM
    make_run(root / "c0", method="crm", algo="sac", seed=0)
    ref = tmp_path / "ref.csv"
    lines = ["task,method,step,seeds,mean_return,min_return,max_return"]
    lines += [f"{TASK_LABEL},hrm-ddpg,{s},20,{s / 100},{s / 200},{s / 50}" for s in range(500, 10001, 500)]
    lines += [f"{TASK_LABEL},td3-crm,{s},20,1.0,0.0,2.0" for s in range(500, 5001, 500)]
    lines += [f"other_task,ddpg-crm,{s},20,1.0,0.0,2.0" for s in range(500, 5001, 500)]
    ref.write_text("\n".join(lines) + "\n")
    rep = build_report(root, tmp_path / "rep", references=[ref], grid_step=GRID)
    assert set(rep.curves[TASK_LABEL]) == {"ddpg-hrm", "sac-crm"}
    ax = rep.figures[TASK_LABEL].axes[0]
    lines_by_label = {ln.get_label(): ln for ln in ax.get_lines()}
    ours = lines_by_label["ddpg-hrm (2 seeds)"]
    theirs = lines_by_label["reference ddpg-hrm (20 seeds)"]
    assert ours.get_linestyle() == "-" and theirs.get_linestyle() == "--"
    assert theirs.get_color() == ours.get_color()
    assert lines_by_label["reference td3-crm (20 seeds)"].get_color() not in {ours.get_color(), lines_by_label["sac-crm (1 seed)"].get_color()}
    # Drawn up to our last step only, with the CSV's values.
    assert max(theirs.get_xdata()) == TOTAL
    np.testing.assert_allclose(theirs.get_ydata(), np.arange(500, TOTAL + 1, 500) / 100)
    assert ax.get_xlabel() == "environment steps" and ax.get_ylabel().startswith("return") and ax.get_title() == TASK_LABEL
    assert {t.get_text() for t in ax.get_legend().get_texts()} >= {"ddpg-hrm (2 seeds)", "reference ddpg-hrm (20 seeds)"}
    # The reference band of a method we ran is drawn, and the legend says what it is.
    assert "faint band: reference min–max" in ax.get_legend().get_title().get_text()
    assert any("other_task" in n for n in rep.notes)
    md = (tmp_path / "rep" / "summary.md").read_text()
    assert "reference ddpg-hrm at 5,000: 50 [25, 100], 20 seeds; ours" in md


def test_runs_of_two_backends_are_two_methods(tmp_path):
    make_run(tmp_path / "r" / "torch", seed=0)
    make_run(tmp_path / "r" / "jax", seed=0, backend="sbx")
    rep = build_report(tmp_path / "r", tmp_path / "rep", grid_step=GRID)
    assert sorted(rep.curves[TASK_LABEL]) == ["sac-crm", "sbx-sac-crm"]


def test_a_real_training_run_is_read(tmp_path):
    from rmdsl.learners import train

    cfg = make_config({
        "task": TASK, "algo": "sac", "method": "crm", "seed": 1, "total_steps": 600, "progress": False,
        "net_arch": [32, 32], "learning_starts": 100, "max_episode_steps": 100, "eval_episodes": 1,
        "buffer_size": 5000, "eval_every": 300, "checkpoint_every": 300,
    })
    run = tmp_path / "runs" / "x"
    train(cfg, run)
    rep = build_report(tmp_path / "runs", tmp_path / "rep", grid_step=100)
    (r,) = rep.runs
    assert (r.task, r.method, r.seed, r.steps_done, r.complete) == (TASK_LABEL, "sac-crm", 1, 600, True)
    c = rep.curves[TASK_LABEL]["sac-crm"]
    assert list(c.step) == list(range(100, 601, 100))
    np.testing.assert_allclose(c.mean, [direct_value(run, int(g)) for g in c.step])
    (s,) = rep.rows
    assert s.final_step == 600 and s.hours > 0 and s.completions_per_episode >= 0
    assert s.hours == pytest.approx(float(RunDir(run).read_rows("eval.csv")[-1]["hours"]))  # the run's own clock


def test_a_run_kept_without_its_checkpoints_and_models_is_complete(tmp_path):
    """The committed evidence under results/ keeps only a run's small files: it still says where the run ended."""
    import shutil

    from rmdsl.learners import train
    from rmdsl.report.runs import read_run

    cfg = make_config({
        "task": "rmdsl/Point1D-Task5-v0", "algo": "sac", "method": "crm", "total_steps": 600, "progress": False,
        "net_arch": [32, 32], "learning_starts": 100, "max_episode_steps": 70, "eval_episodes": 1,
        "buffer_size": 5000, "eval_every": 300, "checkpoint_every": 300,
    })
    run = tmp_path / "x"
    train(cfg, run)
    shutil.rmtree(run / "checkpoints")
    shutil.rmtree(run / "tb")
    (run / "final_model.zip").unlink()
    last_episode = int(RunDir(run).read_rows("episodes.csv")[-1]["step"])
    r = read_run(run)
    assert last_episode < 600 or r.steps_done == 600
    assert r.steps_done == 600 and r.complete


# -- bad inputs: exit 2 with the path ------------------------------------------


def run_cli(args, capsys) -> tuple[int, str]:
    code = main(["report", *map(str, args)])
    return code, capsys.readouterr().err


def test_missing_or_empty_folder(tmp_path, capsys):
    code, err = run_cli([tmp_path / "nope"], capsys)
    assert code == 2 and f"{tmp_path / 'nope'}: no such folder" in err
    (tmp_path / "empty").mkdir()
    code, err = run_cli([tmp_path / "empty"], capsys)
    assert code == 2 and "no run directories" in err and str(tmp_path / "empty") in err
    assert not (tmp_path / "empty" / "report").exists()
    code, err = run_cli([tmp_path / "empty", "--window", "0"], capsys)
    assert code == 2 and "--window" in err


def test_flag_values_are_checked(tmp_path, capsys):
    make_run(tmp_path / "r", seed=0)
    code, err = run_cli([tmp_path, "--grid", str(TOTAL + 1)], capsys)
    assert code == 2 and f"--grid {TOTAL + 1} leaves no grid point for {TASK_LABEL}" in err
    for flag in ("--grid", "--reps", "--window"):
        code, err = run_cli([tmp_path, flag, "1.5"], capsys)
        assert code == 2 and flag in err
    for argv, flag in ((["", ], "DIR"), ([str(tmp_path), "-o", ""], "-o/--out"), ([str(tmp_path), "--reference", ""], "--reference")):
        with pytest.raises(SystemExit) as exc:
            main(["report", *argv])
        assert exc.value.code == 2 and f"argument {flag}: must not be empty" in capsys.readouterr().err
    (tmp_path / "afile").write_text("x")
    code, err = run_cli([tmp_path, "-o", tmp_path / "afile"], capsys)
    assert code == 2 and str(tmp_path / "afile") in err
    assert not (tmp_path / "report").exists()


def set_cell(line_no: int, column: int, value: str):
    """A damage: cell ``column`` of line ``line_no`` (1-based, the header is line 1) becomes ``value``."""
    def damage(text: str) -> str:
        lines = text.splitlines()
        cells = lines[line_no - 1].split(",")
        cells[column] = value
        lines[line_no - 1] = ",".join(cells)
        return "\n".join(lines) + "\n"
    return damage


@pytest.mark.parametrize(
    "damage, expected",
    [
        (set_cell(3, 0, "bad"), ":3: step 'bad' is not a number"),
        (set_cell(4, 2, "NaN"), ":4: return is 'NaN', not a finite number"),
        (set_cell(5, 0, "1"), ":5: step 1 comes after step"),
        (set_cell(1, 0, "steps"), ":1: no 'step' column"),
    ],
)
def test_a_damaged_episodes_csv_names_file_and_line(tmp_path, capsys, damage, expected):
    make_run(tmp_path / "r", seed=0)
    log = tmp_path / "r" / "episodes.csv"
    log.write_text(damage(log.read_text()))
    code, err = run_cli([tmp_path, "-o", tmp_path / "out"], capsys)
    assert code == 2 and f"{log}{expected}" in err, err
    assert not (tmp_path / "out").exists()


def test_an_episodes_csv_that_is_not_text_names_the_file(tmp_path, capsys):
    make_run(tmp_path / "r", seed=0)
    log = tmp_path / "r" / "episodes.csv"
    log.write_bytes(log.read_bytes()[:200] + b"\xff\xfe\x00garbage\n")
    code, err = run_cli([tmp_path], capsys)
    assert code == 2 and f"{log}: unreadable" in err


def test_an_unfinished_last_row_is_a_row_being_written(tmp_path):
    make_run(tmp_path / "r", seed=0)
    log = tmp_path / "r" / "episodes.csv"
    whole = build_report(tmp_path, tmp_path / "a").runs[0].episodes
    with log.open("a") as f:
        f.write("4999,99,12.")  # the writer is in the middle of this row
    assert len(build_report(tmp_path, tmp_path / "b").runs[0].episodes.step) == len(whole.step)


def test_a_damaged_config_names_the_file(tmp_path, capsys):
    make_run(tmp_path / "r", seed=0)
    (tmp_path / "r" / "config.yaml").write_text("task: [unclosed\n")
    code, err = run_cli([tmp_path], capsys)
    assert code == 2 and str(tmp_path / "r" / "config.yaml") in err


@pytest.mark.parametrize(
    "text, expected",
    [
        ("task,method,step,mean\nx,ddpg-crm,1,2\n", ":1: missing column(s) seeds, mean_return, min_return, max_return"),
        ("task,method,step,seeds,mean_return,min_return,max_return\nt,ddpg-crm,10,20,1,0,2\nt,ddpg-crm,20,20,oops,0,2\n",
         ":3: mean_return 'oops' is not a number"),
        ("task,method,step,seeds,mean_return,min_return,max_return\nt,ddpg-quux,10,20,1,0,2\n", ":2: unknown method 'ddpg-quux'"),
        ("task,method,step,seeds,mean_return,min_return,max_return\nt,ddpg-crm,10,20,1,2,0\n", ":2: min_return 2, mean_return 1 and max_return 0 are not in order"),
        ("", ":1: empty"),
    ],
)
def test_a_bad_reference_csv_names_file_and_line(tmp_path, capsys, text, expected):
    make_run(tmp_path / "runs" / "r", seed=0)
    ref = tmp_path / "ref.csv"
    ref.write_text(text)
    code, err = run_cli([tmp_path / "runs", "--reference", ref], capsys)
    assert code == 2 and f"{ref}{expected}" in err, err
    code, err = run_cli([tmp_path / "runs", "--reference", tmp_path / "none.csv"], capsys)
    assert code == 2 and str(tmp_path / "none.csv") in err


def test_missing_matplotlib_names_the_extra(tmp_path, capsys, monkeypatch):
    import sys

    import rmdsl.report

    make_run(tmp_path / "r", seed=0)
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.setitem(sys.modules, name, None)  # importing it (or a submodule) now fails
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.delitem(sys.modules, "rmdsl.report.figures", raising=False)
    monkeypatch.delattr(rmdsl.report, "figures", raising=False)  # as if never imported
    code, err = run_cli([tmp_path], capsys)
    assert code == 2 and 'pip install "rmdsl[report]"' in err
    assert not (tmp_path / "report").exists()


def test_a_run_resumed_to_train_longer_is_reported_to_where_it_got(tmp_path):
    """config.yaml keeps a run's first total_steps when it is resumed for more: its curve must not stop there."""
    root = tmp_path / "sweep"
    paths = []
    for seed in range(2):
        p = root / TASK_LABEL / "sac-crm" / f"seed{seed}"
        make_run(p, seed=seed, total=3000, reached=TOTAL)  # made for 3000 steps, then resumed to 5000
        paths.append(p)
    report = build_report(root, tmp_path / "rep", grid_step=GRID)
    curve = report.curves[TASK_LABEL]["sac-crm"]
    assert int(curve.step[-1]) == TOTAL and report.incomplete == []
    assert curve.mean[-1] == pytest.approx(np.mean([direct_value(p, TOTAL) for p in paths]), abs=1e-9)
    assert report.rows[0].final_step == TOTAL


def test_a_big_episodes_log_is_read_in_a_few_times_its_size(tmp_path):
    """Issue: an 8M-row episodes.csv took 21x its size; the log is now streamed into columns."""
    import subprocess
    import sys

    run = tmp_path / "big"
    run.mkdir()
    n = 400_000
    with open(run / "episodes.csv", "w") as f:
        f.write("step,episode,return,length,completions,terminated,interrupted,steps_per_s,visits_u0,visits_u1\n")
        f.writelines(f"{(i + 1) * 1000},{i + 1},{i * 0.5:.3f},1000,3,0,0,55.2,500,500\n" for i in range(n))
    size = (run / "episodes.csv").stat().st_size
    code = (
        "import resource, sys\n"
        "from rmdsl.runs.run_dir import RunDir\n"
        "from rmdsl.report.runs import read_episodes\n"
        "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        f"e = read_episodes(RunDir({str(run)!r}))\n"
        "assert len(e.step) == %d and e.last_step == %d\n"
        "print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) * 1024)\n" % (n, n * 1000)
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    grown = int(out.stdout.strip())
    assert grown < 6 * size, f"{grown / 1e6:.0f} MB to read a {size / 1e6:.0f} MB log"


def test_a_grid_with_too_many_points_is_refused_with_the_smallest_that_works(tmp_path, capsys):
    from rmdsl.learners import train

    cfg = make_config({
        "task": TASK, "algo": "sac", "method": "crm", "total_steps": 300, "progress": False, "net_arch": [16, 16],
        "learning_starts": 100, "max_episode_steps": 100, "eval_every": 0, "buffer_size": 1000,
    })
    train(cfg, tmp_path / "runs" / "r")
    from rmdsl.report import curves

    old = curves.MAX_GRID_POINTS
    curves.MAX_GRID_POINTS = 100
    try:
        code = main(["report", str(tmp_path / "runs"), "-o", str(tmp_path / "rep"), "--grid", "1"])
    finally:
        curves.MAX_GRID_POINTS = old
    assert code == 2
    err = capsys.readouterr().err
    assert "--grid 1 gives 300 points" in err and "at most 100: use --grid 3 or more" in err


def test_runs_without_a_finished_episode_draw_a_figure_that_says_so(tmp_path, capsys):
    make_run(tmp_path / "runs" / "crm" / "seed0", reached=5)  # shorter than any episode: no rows
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib warned of an empty legend
        code, err = run_cli([tmp_path / "runs", "-o", tmp_path / "out"], capsys)
    assert code == 0, err
    (svg,) = (tmp_path / "out").glob("*.svg")
    assert "no finished episodes yet" in svg.read_text()


def test_where_fewer_seeds_count_the_curve_is_dotted_not_solid():
    """A seed that ends early makes the mean jump; the solid line covers only the steps every seed reached."""
    from rmdsl.report.curves import Curve
    from rmdsl.report.figures import plot_task

    step = np.arange(1, 7) * 1000
    per_seed = np.array([[1, 2, 3, 4, np.nan, np.nan], [5, 6, 7, 8, 9, 10]], dtype=float)
    mean = np.nanmean(per_seed, axis=0)
    curve = Curve("t", "m", step, (~np.isnan(per_seed)).sum(axis=0), mean, np.nanmin(per_seed, axis=0),
                  np.nanmax(per_seed, axis=0), per_seed=per_seed)
    ax = plot_task("t", {"m": curve}).axes[0]
    solid = [line for line in ax.get_lines() if line.get_linestyle() == "-"]
    dotted = [line for line in ax.get_lines() if line.get_linestyle() == ":"]
    assert len(solid) == 1 and list(solid[0].get_xdata()) == [1000, 2000, 3000, 4000]
    assert len(dotted) == 1 and list(dotted[0].get_ydata()) == list(mean)
    assert "dotted: fewer seeds there" in ax.get_legend().get_title().get_text()
    both = Curve("t", "m", step[:4], np.full(4, 2), mean[:4], mean[:4], mean[:4], per_seed=per_seed[:, :4])
    assert [line.get_linestyle() for line in plot_task("t", {"m": both}).axes[0].get_lines()] == ["-"]


def test_a_setting_no_run_of_a_method_reads_is_not_reported_as_a_difference():
    from rmdsl.report.runs import Run
    from rmdsl.report.summary import differing_settings
    from rmdsl.runs.config import FORMER_DEFAULTS, unread_settings

    def run(seed, **config):
        return Run(Path(f"r{seed}"), "t", "m", seed, 10, 10, None, config)

    crm = dict(algo="sac", method="crm", learning_rate=1e-3, hrm_r_max=None, tau=0.005)
    old_crm = dict(crm, hrm_r_max=FORMER_DEFAULTS["hrm_r_max"])  # a run stored before hrm_r_max's default changed
    assert differing_settings([run(0, **crm), run(1, **old_crm)]) == []
    assert differing_settings([run(0, **crm), run(1, **dict(old_crm, learning_rate=3e-4))]) == ["learning_rate"]
    hrm = dict(crm, method="hrm", algo="ddpg")
    assert differing_settings([run(0, **hrm), run(1, **dict(hrm, hrm_r_max=1000.0))]) == ["hrm_r_max"]
    # CrossQ has no target networks: tau is never read by it, always by SAC.
    assert "tau" in unread_settings("crossq", "crm") and "tau" not in unread_settings("sac", "crm")
    assert "crm_prune" in unread_settings("sac", "hrm") and "crm_prune" not in unread_settings("sac", "crm")
    assert differing_settings([]) == []
