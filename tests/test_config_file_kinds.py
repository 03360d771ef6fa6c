"""--config refuses FIFOs, devices and directories before reading (no hang, no endless read)."""

from __future__ import annotations

import os
import sys

import pytest

from rmdsl.errors import RmdslError
from rmdsl.runs.config import load_yaml

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX file kinds")


def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "cfg.yaml"
    os.mkfifo(fifo)
    with pytest.raises(RmdslError, match=r"cfg\.yaml: it is a FIFO"):
        load_yaml(fifo)


def test_device_is_refused(tmp_path):
    with pytest.raises(RmdslError, match="/dev/zero: it is a character device"):
        load_yaml("/dev/zero")


def test_directory_is_refused(tmp_path):
    with pytest.raises(RmdslError, match="it is a directory"):
        load_yaml(tmp_path)


def test_regular_file_still_reads(tmp_path):
    cfg = tmp_path / "ok.yaml"
    cfg.write_text("seed: 3\n", encoding="utf-8")
    assert load_yaml(cfg) == {"seed": 3}


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(RmdslError, match="cannot read config .*nope.yaml"):
        load_yaml(tmp_path / "nope.yaml")


def test_cli_fifo_config_exits_2(tmp_path, capsys):
    from rmdsl.cli import main

    fifo = tmp_path / "cfg.yaml"
    os.mkfifo(fifo)
    assert main(["train", "tasks/ant/task1.rm", "--config", str(fifo)]) == 2
    assert "FIFO" in capsys.readouterr().err
