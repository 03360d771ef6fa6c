"""A task's env settings that the environment cannot take are clear errors (exit 2), and
``--out`` never writes into a folder of other files."""

from __future__ import annotations

import pytest

from rmdsl.cli import main

CASES = {
    'env "rmdsl/PointMass1D-v0" { dim = 5 }': "dim must be 1 or 2",
    'env "rmdsl/PointMass1D-v0" { dim = 1, max_speed = -1 }': "max_speed must be a finite number > 0",
    'env "HalfCheetah-v5" { frame_skip = 0 }': "ZeroDivisionError",
    'env "HalfCheetah-v5" { reset_noise_scale = 1e308 }': "reset_noise_scale of 'HalfCheetah-v5' must be a finite number",
    'env "HalfCheetah-v5" { ctrl_cost_weight = "abc" }': "ctrl_cost_weight of 'HalfCheetah-v5' must be a finite number",
    'env "HalfCheetah-v5" { xml_file = "/etc/passwd" }': "cannot make environment 'HalfCheetah-v5' with xml_file",
    'env "HalfCheetah-v5" { render_mode = "human" }': "render_mode is not a setting of the env block",
}


@pytest.mark.parametrize("env_line", sorted(CASES))
def test_env_settings_the_env_refuses(tmp_path, capsys, env_line):
    task = tmp_path / "t.rm"
    task.write_text(f"task t\n{env_line}\nprop a = x >= 1\nspec F a\n")
    assert main(["env", str(task), "--steps", "3"]) == 2
    err = capsys.readouterr().err
    assert CASES[env_line] in err
    assert "internal error" not in err


def test_out_into_a_folder_of_other_files_is_refused(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "task.rm").write_text("my notes")
    (out / "final_model.zip").write_bytes(b"precious")
    code = main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "10", "--out", str(out), "--no-progress"])
    assert code == 2
    assert "not a run" in capsys.readouterr().err
    assert (out / "task.rm").read_text() == "my notes"
    assert (out / "final_model.zip").read_bytes() == b"precious"
    assert sorted(p.name for p in out.iterdir()) == ["final_model.zip", "task.rm"]


def test_out_into_an_empty_folder_is_fine(tmp_path, capsys):
    out = tmp_path / "empty"
    out.mkdir()
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--steps", "10", "--out", str(out), "--no-progress",
                 "--set", "eval_every=0"]) == 0
    assert (out / "config.yaml").exists()
