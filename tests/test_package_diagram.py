"""The README's package diagram (examples/figures/packages.dot) draws exactly the layering test's edges."""

from __future__ import annotations

import re
from pathlib import Path

from tests.test_layering import DIRECT

DIAGRAM = Path(__file__).resolve().parents[1] / "examples" / "figures" / "packages.dot"


def test_diagram_edges_are_the_allowed_package_edges():
    text = re.sub(r"//[^\n]*", "", DIAGRAM.read_text(encoding="utf-8"))
    drawn = {(a, b) for a, b in re.findall(r"\b(\w+)\s*->\s*(\w+)", text)}
    allowed = {(dep, unit) for unit, deps in DIRECT.items() if unit not in ("rmdsl", "__main__") for dep in deps if dep != "rmdsl"}
    assert drawn == allowed
