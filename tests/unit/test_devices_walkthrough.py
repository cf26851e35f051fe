"""docs/devices.md's first-day walkthrough block (scan, assign, calibrate, up): what it runs."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


DOC = REPO / "docs" / "devices.md"


def walkthrough_lines() -> list[str]:
    block = re.search(r"```bash walkthrough\n(.*?)```", DOC.read_text(), re.S)
    assert block, "docs/devices.md lost its walkthrough block"
    return [line for line in block[1].splitlines() if line.strip() and not line.startswith("#")]


def test_the_walkthrough_uses_scan_assign_calibrate_and_up():
    text = " ".join(walkthrough_lines())
    for step in (
        "teleop bands scan",
        "teleop bands assign",
        "teleop calibrate",
        "teleop up --device myo",
    ):
        assert step in text
