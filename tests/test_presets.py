"""Shipped presets: what their files state is what a run gets, and they can be overridden."""

from __future__ import annotations

import pytest
import yaml

from rmdsl.cli import main
from rmdsl.learners.baselines_ddpg import uses_baselines_ddpg
from rmdsl.runs.config import make_config
from rmdsl.runs.presets import list_presets, load_preset, preset_names
from rmdsl.runs.run_dir import RunDir
from rmdsl.resources import data_path


def test_the_two_original_recipes_are_shipped():
    assert {"original-ddpg-crm", "original-ddpg-hrm"} <= set(preset_names())


@pytest.mark.parametrize("name", preset_names())
def test_preset_file_is_what_the_resolved_config_holds(name):
    preset = load_preset(name)
    raw = yaml.safe_load((data_path("presets") / f"{name}.yaml").read_text())
    config = make_config(preset.settings, {"task": "rmdsl/Point1D-Task1-v0"})
    for key, value in raw["settings"].items():
        assert getattr(config, key) == value, key
    assert preset.reproduces and preset.departures
    assert "reward_machines" in preset.path.read_text()  # the file says where its settings were read


def test_original_ddpg_crm_is_baselines_ddpg_with_the_originals_settings():
    c = make_config(load_preset("original-ddpg-crm").settings, {"task": "x.rm"})
    assert uses_baselines_ddpg(c)
    assert (c.algo, c.method, c.net_arch, c.activation) == ("ddpg", "crm", [256, 256], "relu")
    assert (c.train_freq, c.gradient_steps, c.tau, c.actor_lr, c.critic_lr, c.critic_l2) == (100, 50, 0.01, 1e-4, 1e-3, 1e-2)
    assert (c.param_noise, c.param_noise_interval, c.action_noise, c.crm_prune) == (0.2, 50, 0.0, True)
    assert c.batch_size is None  # derived: 100 per machine state, as the original


def test_original_ddpg_hrm_controller():
    c = make_config(load_preset("original-ddpg-hrm").settings, {"task": "x.rm"})
    assert c.method == "hrm" and uses_baselines_ddpg(c)
    assert c.hrm_controller_net_arch == [64, 64] and c.hrm_controller_lr == 1e-3
    assert (c.hrm_controller_learning_starts, c.hrm_controller_target_update_interval) == (100, 100)
    assert c.hrm_r_max == 1000.0


def test_list_presets_prints_name_source_and_settings(capsys):
    assert main(["train", "--list-presets"]) == 0
    out = capsys.readouterr().out
    for preset in list_presets():
        assert f"{preset.name}: {preset.reproduces}" in out
    assert "param_noise = 0.2" in out


def test_unknown_preset_names_the_closest(capsys):
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--preset", "original-ddpg-cr"]) == 2
    assert "did you mean 'original-ddpg-crm'" in capsys.readouterr().err


def test_flags_and_set_override_a_preset(tmp_path, capsys):
    out = tmp_path / "run"
    code = main([
        "train", "rmdsl/Point1D-Task1-v0", "--preset", "original-ddpg-crm", "--steps", "300", "--seed", "3",
        "--out", str(out), "--no-progress", "--set", "critic_l2=0.5", "--set", "eval_every=0",
    ])
    assert code == 0, capsys.readouterr().err
    stored = RunDir(out).read_config()
    assert stored["critic_l2"] == 0.5 and stored["seed"] == 3 and stored["total_steps"] == 300
    assert stored["param_noise"] == 0.2 and stored["train_freq"] == 100  # from the preset


def test_baselines_settings_need_ddpg(capsys):
    assert main(["train", "rmdsl/Point1D-Task1-v0", "--algo", "sac", "--set", "param_noise=0.2", "--steps", "10"]) == 2
    assert "only to --algo ddpg" in capsys.readouterr().err


def test_preset_with_resume_is_refused(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path), "--preset", "original-ddpg-crm"]) == 2
    assert "--preset cannot change them" in capsys.readouterr().err
