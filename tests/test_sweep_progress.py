"""The sweep's steps/s: measured from the steps it sees runs reach, not from the runs' own averages."""

from __future__ import annotations

import pytest

from rmdsl.sweep.progress import StepRates


def test_a_run_seen_once_has_no_rate_yet():
    rates = StepRates()
    rates.observe("a", 5000, now=0.0)  # e.g. a resumed run's last row, written by an earlier process
    assert rates.total(now=1.0) == 0.0


def test_the_rate_is_the_steps_gained_over_the_window():
    rates = StepRates(window=60.0)
    # Warm-up: 1000 random steps in 2 s (500 steps/s); then training at 50 steps/s.
    rates.observe("a", 0, now=0.0)
    rates.observe("a", 1000, now=2.0)
    for k in range(1, 41):
        rates.observe("a", 1000 + 50 * 2 * k, now=2.0 + 2 * k)
    # 80 s in: the warm-up has left the 60 s window.
    assert rates.total(now=82.0) == pytest.approx(50.0, rel=0.05)


def test_a_run_that_stops_gaining_steps_slows_down_and_runs_add_up():
    rates = StepRates(window=60.0)
    rates.observe("a", 0, now=0.0)
    rates.observe("a", 600, now=10.0)
    rates.observe("b", 0, now=0.0)
    rates.observe("b", 300, now=10.0)
    assert rates.total(now=10.0) == pytest.approx(60.0 + 30.0)
    assert rates.total(now=20.0) == pytest.approx(30.0 + 15.0)  # nothing new for 10 s


def test_a_restart_from_a_checkpoint_and_an_ended_run_are_measured_afresh():
    rates = StepRates()
    rates.observe("a", 0, now=0.0)
    rates.observe("a", 1000, now=10.0)
    rates.observe("a", 800, now=11.0)  # resumed from the checkpoint at 800
    assert rates.total(now=11.0) == 0.0
    rates.observe("a", 900, now=12.0)
    assert rates.total(now=12.0) == pytest.approx(100.0)
    rates.forget(keep=set())
    assert rates.total(now=13.0) == 0.0
