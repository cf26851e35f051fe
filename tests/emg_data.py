"""Where the tests find the shared Myo recordings (never copied into the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def myo_root() -> Path:
    """``shared/data/emg/myo-readings`` beside the repository (as in CI), else /work/shared."""
    for shared in (REPO / ".." / "shared", Path("/work/shared")):
        root = shared / "data" / "emg" / "myo-readings"
        if root.is_dir():
            return root.resolve()
    pytest.skip(
        "real EMG recordings not found: expected "
        "../shared/data/emg/myo-readings beside the repository"
    )


def session_dir(name: str) -> Path:
    path = myo_root() / "right_hand" / name
    if not path.is_dir():
        pytest.skip(f"session {name} not in the shared recordings")
    return path
