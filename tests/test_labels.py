"""Method and task labels: labels round-trip, bad labels are refused, tasks match the reference's names."""

from __future__ import annotations

import csv

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rmdsl.compiler.shipped import SHIPPED_TASKS
from rmdsl.errors import RmdslError
from rmdsl.runs.config import ALGOS, BACKENDS, METHODS
from rmdsl.runs.names import MethodSpec, method_label, parse_method, task_label

from tests.conftest import REFERENCE_CURVES as REFERENCE


@given(st.sampled_from(ALGOS), st.sampled_from(METHODS), st.booleans(), st.sampled_from(BACKENDS))
def test_labels_round_trip(algo, method, shaping, backend):
    label = method_label(algo, method, shaping, backend)
    assert parse_method(label) == MethodSpec(algo, method, shaping, backend)
    assert parse_method(label.upper()).label == label
    assert parse_method(f"{backend}-{method}-{algo}" + ("-shaping" if shaping else "")).label == label
    assert parse_method(f"{backend}-{algo}-{method}").settings()["backend"] == backend


def test_the_default_backend_is_left_out_of_labels():
    assert method_label("sac", "crm") == "sac-crm" == parse_method("sb3-sac-crm").label
    assert method_label("sac", "crm", backend="sbx") == "sbx-sac-crm"
    assert parse_method("sac-crm").backend == "sb3"


@pytest.mark.parametrize("bad", ["sac", "crm", "sac-crm-rs", "sac-crm-shaping-x", "", "a2c-crm", "sac-hrm-", "crm-crm",
                                 "sbx-crm", "jax-sac-crm", "sbx-sbx-sac-crm", "sac-crm-sbx"])
def test_bad_method_labels_name_the_valid_parts(bad):
    with pytest.raises(RmdslError, match="ALGO-METHOD"):
        parse_method(bad)


def test_task_labels():
    assert task_label("tasks/half_cheetah/task1.rm") == "half_cheetah_task1"
    assert task_label("rmdsl/HalfCheetah-Task1-v0") == "half_cheetah_task1"
    assert task_label("rmdsl/Ant-Task3-v0") == "ant_task3"
    assert task_label("rmdsl/Point1D-Task2-v0") == "Point1D-Task2-v0"
    assert task_label("x.rm", env_id="rmdsl/PointMass1D-v0") == "x-on-PointMass1D-v0"
    labels = {task_label(t) for t in SHIPPED_TASKS}
    assert len(labels) == len(SHIPPED_TASKS)


def test_reference_names_are_labels():
    with REFERENCE.open() as f:
        rows = list(csv.DictReader(f))
    assert {r["task"] for r in rows} <= {task_label(t) for t in SHIPPED_TASKS}
    for r in rows:
        parse_method(r["method"])
