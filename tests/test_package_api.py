"""The public names of the learner package, imported lazily."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import rmdsl.learners


def test_train_is_the_function_and_its_module_has_another_name():
    module = importlib.import_module("rmdsl.learners.training")  # binds the package attribute, as any import does
    from rmdsl.learners import train

    assert inspect.isfunction(train) and train is module.train
    assert rmdsl.learners.training is module  # the submodule keeps its own name: nothing to rebind


#: Public name -> (the module that defines it, class or function).
PUBLIC = {
    "CRMPPO": ("rmdsl.learners.crm_ppo", "class"),
    "CRMReplayBuffer": ("rmdsl.learners.crm_buffer", "class"),
    "CounterfactualMachine": ("rmdsl.learners.crm_buffer", "class"),
    "HRM": ("rmdsl.learners.hrm.learner", "class"),
    "ResolvedRun": ("rmdsl.learners.resolved_run", "class"),
    "TrainConfig": ("rmdsl.runs.config", "class"),
    "TrainResult": ("rmdsl.learners.training", "class"),
    "evaluate": ("rmdsl.learners.training", "function"),
    "make_config": ("rmdsl.runs.config", "function"),
    "train": ("rmdsl.learners.training", "function"),
}


def test_every_public_name_is_the_class_or_function_of_its_module():
    assert rmdsl.learners.__all__ == sorted(PUBLIC)
    for name, (module, kind) in PUBLIC.items():
        obj = getattr(rmdsl.learners, name)
        assert (inspect.isclass(obj) if kind == "class" else inspect.isfunction(obj)), (name, obj)
        assert (obj.__module__, obj.__name__) == (module, name)
        assert getattr(importlib.import_module(module), name) is obj


def test_the_cli_parser_and_config_need_no_torch():
    code = "import sys, rmdsl.cli, rmdsl.runs.config; rmdsl.cli.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
