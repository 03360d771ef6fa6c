"""Pinning local sweep workers to CPUs (``rmc sweep --cpus``): the list syntax, the assignment, the OS's view."""

from __future__ import annotations

import os
from collections import Counter

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rmdsl.cli import main
from rmdsl.errors import RmdslError
from rmdsl.sweep.cpus import least_used, parse_cpus
from rmdsl.sweep.local import LocalPool
from rmdsl.sweep.worker import SKIPPED, Job

pinning = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="the OS cannot pin processes")


def test_lists_and_ranges_in_the_order_given_without_repeats():
    allowed = range(8)
    assert parse_cpus("0,2-3", allowed) == (0, 2, 3)
    assert parse_cpus("5, 1", allowed) == (5, 1)
    assert parse_cpus("1-2,2,0-1", allowed) == (1, 2, 0)
    assert parse_cpus("7", allowed) == (7,)


@pytest.mark.parametrize("text, says", [
    ("a", "'a' is not a CPU number"),
    ("1,", "'' is not a CPU number"),
    ("3-1", "'3-1' is not a range"),
    ("-1", "'-1' is not a CPU number"),
    ("1-x", "'1-x' is not a CPU number"),
    ("2,9", "CPU 9 is not one this process may use (0,1,2,3)"),
])
def test_bad_lists_name_the_item(text, says):
    with pytest.raises(RmdslError, match="--cpus") as err:
        parse_cpus(text, range(4))
    assert says in str(err.value)


@given(st.lists(st.integers(0, 7), min_size=1, max_size=6, unique=True), st.lists(st.integers(0, 7), max_size=12))
def test_least_used_is_the_first_of_the_least_held(cpus, held):
    cpus = tuple(cpus)
    counts = Counter(h for h in held if h in cpus)
    fewest = min(counts[c] for c in cpus)
    assert least_used(cpus, held) == next(c for c in cpus if counts[c] == fewest)


def test_workers_share_cpus_round_robin():
    held: list[int] = []
    for _ in range(7):
        held.append(least_used((3, 1), held))
    assert held == [3, 1, 3, 1, 3, 1, 3]


def _quick_job(tmp_path, n: int) -> Job:
    """A job the worker answers at once: its sweep has already asked it to stop."""
    stop = tmp_path / "stop"
    stop.write_text("session\n")
    return Job(f"t/m/seed{n}", str(tmp_path / f"run{n}"), {}, "", str(tmp_path / f"log{n}"), str(tmp_path / f"hb{n}"),
               str(stop), "session")


@pinning
def test_each_worker_runs_on_its_cpu(tmp_path):
    cpus = tuple(sorted(os.sched_getaffinity(0)))[:2]
    pool = LocalPool(len(cpus), cpus)
    try:
        for n in range(len(cpus)):
            pool.submit(_quick_job(tmp_path, n))
        assert {pid: {cpu} for pid, cpu in pool.worker_cpus().items()} == {
            pid: os.sched_getaffinity(pid) for pid in pool.worker_cpus()}
        assert sorted(pool.worker_cpus().values()) == sorted(cpus)
        outcomes = []
        while len(outcomes) < len(cpus):
            outcomes += pool.wait(30)
        assert {o.status for o in outcomes} == {SKIPPED}
    finally:
        pool.close()


def test_unpinned_workers_keep_the_drivers_cpus(tmp_path):
    pool = LocalPool(1)
    try:
        pool.submit(_quick_job(tmp_path, 0))
        [(pid, cpu)] = pool.worker_cpus().items()
        assert cpu is None
        if hasattr(os, "sched_getaffinity"):
            assert os.sched_getaffinity(pid) == os.sched_getaffinity(0)
        assert [o.status for o in pool.wait(30)] == [SKIPPED]
    finally:
        pool.close()


def test_cli_refuses_bad_cpus_before_running(tmp_path, capsys):
    study = tmp_path / "s.yaml"
    study.write_text("tasks: [rmdsl/Point1D-Task1-v0]\nmethods: [sac-crm]\nsteps: 100\n")
    assert main(["sweep", str(study), "--cpus", "0-x"]) == 2
    assert "--cpus '0-x'" in capsys.readouterr().err
    assert main(["sweep", str(study), "--cpus", "0", "--backend", "ray"]) == 2
    assert "--cpus applies to --backend local only" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_tune_takes_the_same_backend_flags(tmp_path, capsys):
    assert main(["tune", str(tmp_path / "any.yaml"), "--cpus", "9999"]) == 2
    assert "CPU 9999 is not one this process may use" in capsys.readouterr().err
    assert main(["tune", str(tmp_path / "any.yaml"), "--cpus", "0", "--backend", "ray"]) == 2
    assert "--cpus applies to --backend local only" in capsys.readouterr().err
