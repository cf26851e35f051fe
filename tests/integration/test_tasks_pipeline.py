"""One pick-and-place trial through every process (issue 5): bands and EMG simulated by ingest,
kinematics, emg, sync and the robot with the task's scene, each its own process over a router."""

from __future__ import annotations

import pytest
from rich.console import Console

from common.task_layout import TIME_LIMIT_S
from teleop.bench.tasks import run_trial

pytestmark = pytest.mark.integration


def test_the_armband_operator_picks_and_places_the_cube_through_the_pipeline(tmp_path):
    result = run_trial(
        "pick_and_place", "armband", seed=7, console=Console(stderr=True), log_dir=tmp_path / "logs"
    )
    assert result.success, result.detail
    assert "from the mark" in result.detail
    assert 5.0 < result.completion_time_s < TIME_LIMIT_S
    assert (
        result.joint_limit_margin_rad > 0
    )  # no arm joint ever left its limits (RobotState at 100 Hz)
