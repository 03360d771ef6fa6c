"""Shared test fixtures and paths."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"
#: Data from outside the project, copied into the repository (see its README).
REFERENCE_DIR = ROOT / "examples" / "reference"
LEGACY_DIR = REFERENCE_DIR / "legacy_rm"
REFERENCE_CURVES = REFERENCE_DIR / "ddpg_crm_halfcheetah.csv"

# Keep torch from oversubscribing the 2 CI cores when learner tests run.
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(autouse=True)
def _ieee_subnormals():
    """Gives every test IEEE subnormals back, should one leave them flushed.

    Runs restore the float mode themselves (:mod:`rmdsl.learners.subnormals`),
    but a test or benchmark helper that calls ``torch.set_flush_denormal``
    directly would leave the CPU's FTZ/DAZ mode on for the rest of the
    process, which zeroes float64 and Python floats too and makes
    Hypothesis's ``st.floats`` refuse to run. Torch is not imported here for
    tests that never load it.
    """
    yield
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_flush_denormal(False)


@pytest.fixture
def legacy_dir() -> Path:
    """The reference legacy machines (the original code's files)."""
    return LEGACY_DIR
