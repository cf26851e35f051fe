"""The viewer draws a task: the scene named by the TaskState, the cube where it says,
the verdict."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import rerun as rr

from schemas.messages import TaskOutcome, TaskState
from services.viewer.layout import blueprint
from services.viewer.recorder import ViewerRecorder

RERUN = Path(sys.executable).with_name("rerun")


def test_a_task_state_puts_the_scene_the_cube_and_the_verdict_in_the_recording(tmp_path):
    rrd = tmp_path / "task.rrd"
    rr.init("test_tasks_viewer", default_blueprint=blueprint())
    rr.save(str(rrd))
    rec = ViewerRecorder()
    for i, outcome in enumerate((TaskOutcome.RUNNING, TaskOutcome.SUCCESS)):
        rec.on_task(
            TaskState(
                session="v",
                seq=i,
                source_ts_ns=time.time_ns(),
                task="pick_and_place",
                scene_seed=2,
                outcome=outcome,
                steps_done=1 + i,
                steps_total=2,
                elapsed_s=5.0 + i,
                detail="x",
                object_position_m=(0.33, -0.2, 0.365),
                object_quaternion=(1.0, 0.0, 0.0, 0.0),
            )
        )
        rec.flush()
    rr.disconnect()
    printed = subprocess.run(
        [str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True, check=True
    ).stdout
    for entity in (
        "/world/task/scene/table",
        "/world/task/scene/target",
        "/world/task/cube",
        "/task",
    ):
        assert entity in printed, entity
