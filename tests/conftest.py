"""Shared test fixtures and paths."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"
SHARED = (ROOT / ".." / "shared").resolve()
LEGACY_DIR = SHARED / "reference" / "legacy_rm"

# Keep torch from oversubscribing the 2 CI cores when learner tests run.
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture
def legacy_dir() -> Path:
    """The reference legacy machines (skips when ../shared is absent)."""
    if not LEGACY_DIR.is_dir():
        pytest.skip("../shared/reference/legacy_rm not available")
    return LEGACY_DIR
