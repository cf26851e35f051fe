"""`teleop bench calibration --json`, in this process."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner


def test_bench_calibration_json():
    from teleop.cli import app

    result = CliRunner().invoke(
        app, ["bench", "calibration", "--json", "--trials", "4", "--duration-min", "10"]
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    exact, held = report["calibration"]["exact_poses"], report["calibration"]["held_poses"]
    assert exact["heading_error_deg"]["max"] < 0.3 and exact["mount_error_deg"]["max"] < 0.3
    # Blind to the bands' mounts, the one-pose calibration is far worse than the two-pose one.
    assert exact["one_pose_wrist_mm"]["median"] > 10 * exact["two_pose_wrist_mm"]["median"]
    assert (
        held["heading_error_deg"]["median"] > exact["heading_error_deg"]["median"]
    )  # people are not exact
    same = report["drift"]["cases"]["same_direction"]
    # 10 min at 0.5°/min: 5° of heading error without re-zeroing, about 1° with one every 2 min.
    assert same["no_rezero"]["heading_error_deg"]["median"] == pytest.approx(5.0, abs=1.0)
    assert (
        same["rezero_exact_pose"]["wrist_rms_mm"]["max"]
        < same["no_rezero"]["wrist_rms_mm"]["median"] / 3
    )
