"""The public names of the learner package, imported lazily."""

from __future__ import annotations

import importlib
import subprocess
import sys

import rmdsl.learners


def test_train_is_the_function_even_after_its_submodule_is_imported():
    module = importlib.import_module("rmdsl.learners.train")  # binds the package attribute, as any import does
    from rmdsl.learners import train

    assert callable(train) and train is module.train
    assert rmdsl.learners.train is module.train


def test_every_public_name_resolves():
    for name in rmdsl.learners.__all__:
        assert getattr(rmdsl.learners, name) is not None


def test_the_cli_parser_and_config_need_no_torch():
    code = "import sys, rmdsl.cli, rmdsl.runs.config; rmdsl.cli.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
