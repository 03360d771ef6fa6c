"""A run's logs read one way: every reader leaves out a half-written last row, and one function says how far a run got."""

from __future__ import annotations

import json

import pytest

from rmdsl.report.runs import read_episodes
from rmdsl.runs.csv_log import ends_mid_row, last_row, log_dicts, log_records
from rmdsl.runs.run_dir import EPISODES, EVAL, RunDir, read_progress
from rmdsl.sweep.status import run_facts

HEADER = "step,return,interrupted\r\n"
ROWS = "10,1.5,0\r\n20,2.5,0\r\n"


@pytest.mark.parametrize(
    "cut",
    [
        "30,3.",  # the writer is in the middle of a value
        "30,3.5,0",  # the row is written, its line end is not
        "30,3.5,0\r",  # half of the line end
    ],
)
def test_every_reader_leaves_out_a_half_written_last_row(tmp_path, cut):
    log = tmp_path / EPISODES
    log.write_text(HEADER + ROWS + cut, newline="")
    assert ends_mid_row(log)
    assert list(log_records(log)) == [["step", "return", "interrupted"], ["10", "1.5", "0"], ["20", "2.5", "0"]]
    assert [r["step"] for r in log_dicts(log)] == ["10", "20"]
    assert last_row(log) == {"step": "20", "return": "2.5", "interrupted": "0"}
    middle = len(cut) + len("20,2.5,0\r\n") + 3  # from the middle of the file: the end of a row, one row, the cut
    assert last_row(log, max_bytes=middle)["step"] == "20"
    assert read_episodes(RunDir(tmp_path)).step.tolist() == [10, 20]
    assert RunDir(tmp_path).truncate_log(EPISODES, max_step=100) == 2  # resume drops it from the file
    assert log.read_bytes() == (HEADER + ROWS).encode() and not ends_mid_row(log)


def test_a_whole_log_is_read_whole(tmp_path):
    log = tmp_path / EPISODES
    log.write_text(HEADER + ROWS, newline="")
    assert not ends_mid_row(log)
    assert len(list(log_records(log))) == 3 and len(log_dicts(log)) == 2
    assert last_row(log)["step"] == "20"
    log.write_text(HEADER[:7], newline="")  # the header being written: it is given, with no rows
    assert list(log_records(log)) == [["step", "re"]] and log_dicts(log) == [] and last_row(log) is None
    log.write_text("", newline="")
    assert list(log_records(log)) == [] and not ends_mid_row(log)


def _checkpoint(run, step: int, state: dict | None = None) -> None:
    ckpt = run.checkpoints / f"step-{step:09d}"
    ckpt.mkdir(parents=True)
    (ckpt / "state.json").write_text(json.dumps(state if state is not None else {"step": step, "episodes": 1}))


def test_progress_is_the_furthest_of_checkpoint_and_logs(tmp_path):
    run = RunDir(tmp_path)
    (tmp_path / "config.yaml").write_text("{}\n")
    assert read_progress(run).steps == 0 and read_progress(run).last_episode is None
    (tmp_path / EPISODES).write_text(HEADER + ROWS + "30,3.", newline="")
    assert (read_progress(run).logged_step, read_progress(run).steps) == (20, 20)
    (tmp_path / EVAL).write_text("step,mean_return,hours\n40,1,0.1\n")  # kept without its checkpoints
    assert read_progress(run).steps == 40
    _checkpoint(run, 50)
    progress = read_progress(run)
    assert (progress.checkpoint_step, progress.logged_step, progress.steps) == (50, 40, 50)
    assert progress.last_episode["step"] == "20"
    facts = run_facts(tmp_path)  # rmc sweep --status reads the same
    assert (facts.checkpoint_step, facts.steps, facts.last_return) == (50, 50, 2.5)


def test_a_damaged_checkpoint_counts_no_steps_and_a_bad_step_cell_none(tmp_path):
    run = RunDir(tmp_path)
    _checkpoint(run, 50, state={"step": 49})  # says another step than its name
    (tmp_path / EPISODES).write_text(HEADER + "12.5,1,0\r\n", newline="")
    assert read_progress(run).steps == 0
