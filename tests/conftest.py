"""Shared test fixtures and paths."""

from __future__ import annotations

import os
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


@pytest.fixture
def legacy_dir() -> Path:
    """The reference legacy machines (the original code's files)."""
    return LEGACY_DIR
