"""Output paths never destroy what they point at (rmdsl.fileio and the CLI's -o).

Device nodes are made with ``mknod`` under a temporary folder, never on the
real ``/dev``; the tests that need it run as root (CI does) and are skipped
otherwise.
"""

from __future__ import annotations

import errno
import os
import stat
import subprocess
import sys
import threading

import pytest

from rmdsl.cli import main
from rmdsl.errors import OutputError
from rmdsl.fileio import write_bytes, write_text
from tests.conftest import ROOT

TASK = str(ROOT / "tasks" / "half_cheetah" / "task1.rm")
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="mknod of device nodes needs root")


def _null_device(path):
    os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 3))  # the same device as /dev/null
    return path


def _full_device(path):
    os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(1, 7))  # the same device as /dev/full
    return path


def test_new_and_existing_regular_files_are_replaced_atomically(tmp_path):
    target = tmp_path / "sub" / "m.json"
    write_text(target, "one")
    assert target.read_text() == "one"
    target.chmod(0o640)
    write_text(target, "two")
    assert target.read_text() == "two"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640  # the rename keeps the file's permissions
    assert sorted(p.name for p in target.parent.iterdir()) == ["m.json"]  # no temporary file left


def test_symlink_is_followed_and_stays_a_link(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert write_text(link, "new") == real
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_text() == "new"


def test_chain_of_symlinks_and_dangling_link(tmp_path):
    real = tmp_path / "d" / "real.txt"
    real.parent.mkdir()
    a, b = tmp_path / "a", tmp_path / "b"
    b.symlink_to(real)  # dangling: creates its target, as open(path, "w") would
    a.symlink_to(b)
    write_text(a, "x")
    assert a.is_symlink() and b.is_symlink() and real.read_text() == "x"


def test_symlink_loop_is_a_clear_error(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.symlink_to(b)
    b.symlink_to(a)
    with pytest.raises(OutputError, match="cannot write"):
        write_text(a, "x")


@needs_root
def test_character_device_is_written_in_place_not_replaced(tmp_path):
    dev = _null_device(tmp_path / "null")
    write_text(dev, "discarded")
    st = os.stat(dev)
    assert stat.S_ISCHR(st.st_mode) and st.st_rdev == os.makedev(1, 3)


@needs_root
def test_full_device_fails_loudly(tmp_path):
    dev = _full_device(tmp_path / "full")
    with pytest.raises(OutputError, match="No space left"):
        write_text(dev, "x")
    assert stat.S_ISCHR(os.stat(dev).st_mode)


def test_folder_is_refused(tmp_path):
    (tmp_path / "out").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        write_text(tmp_path / "out", "x")


def test_fifo_without_reader_is_refused_at_once(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="no process is reading"):
        write_text(fifo, "x")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_fifo_with_reader_gets_the_data(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    opened = threading.Event()

    def read():
        with open(fifo, "rb") as f:  # blocks until the writer opens
            opened.set()
            got.append(f.read())

    reader = threading.Thread(target=read)
    reader.start()
    # O_NONBLOCK open of the writer fails until the reader has opened; retry briefly.
    data = b"y" * 200_000  # more than a pipe buffer: the writer must wait for the reader
    for _ in range(200):
        try:
            write_bytes(fifo, data)
            break
        except OutputError:
            threading.Event().wait(0.01)
    reader.join(10)
    assert got == [data]


def test_failed_temp_file_creation_names_the_path(tmp_path, monkeypatch):
    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "open", no_space)
    with pytest.raises(OutputError, match=r"cannot write .*m\.json: No space left"):
        write_text(tmp_path / "m.json", "x")


# --- through the CLI: every -o goes through the same writer --------------------------------


@needs_root
@pytest.mark.parametrize("command", [["compile", TASK, "-o"], ["render", TASK, "-o"]])
def test_cli_output_to_device_node_keeps_it(tmp_path, command, capsys):
    dev = _null_device(tmp_path / "null.dot")  # .dot: render needs no Graphviz
    assert main([*command, str(dev)]) == 0
    assert stat.S_ISCHR(os.stat(dev).st_mode)


@needs_root
@pytest.mark.parametrize("command", [["compile", TASK, "-o"], ["render", TASK, "-o"]])
def test_cli_output_to_full_device_exits_2(tmp_path, command, capsys):
    dev = _full_device(tmp_path / "full.dot")
    assert main([*command, str(dev)]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "internal error" not in err


def test_cli_output_through_symlink(tmp_path, capsys):
    real = tmp_path / "real.json"
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert main(["compile", TASK, "-o", str(link)]) == 0
    assert link.is_symlink() and '"states"' in real.read_text()


def test_cli_output_to_folder_exits_2(tmp_path, capsys):
    assert main(["compile", TASK, "-o", str(tmp_path), "--format", "json"]) == 2
    assert "is a folder" in capsys.readouterr().err


@needs_root
def test_stdout_on_full_device_exits_nonzero_with_message(tmp_path):
    dev = _full_device(tmp_path / "full")
    with open(dev, "w") as out:
        proc = subprocess.run(
            [sys.executable, "-m", "rmdsl", "compile", TASK], stdout=out, stderr=subprocess.PIPE, text=True, timeout=60
        )
    assert proc.returncode == 2
    assert "No space left on device" in proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr


def test_a_hard_linked_target_gets_a_file_of_its_own_as_readme_says(tmp_path):
    from rmdsl.fileio import write_text

    target, other = tmp_path / "out.json", tmp_path / "other-name.json"
    target.write_text("old")
    other.hardlink_to(target)
    write_text(target, "new")
    assert target.read_text() == "new" and other.read_text() == "old"  # atomic replace: the link is broken, as documented
