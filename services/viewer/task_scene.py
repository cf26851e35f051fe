"""The task scene in the rerun recording (``robot --scene``): what the robot's TaskState names.

The table, walls, waypoints, receiver and target are logged once, static, from the layout of the
task and seed the TaskState carries (``common.task_layout``: the same geometry the
robot simulates); the cube follows the pose in each TaskState; every change of the verdict goes
to a text log.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from common.task_layout import (
    CUBE_EDGE_M,
    TABLE_BOX,
    Box,
    FreeMotionLayout,
    HandoverLayout,
    PickAndPlaceLayout,
    layout,
)
from schemas.messages import TaskState
from services.viewer.layout import TASK_LOG, TASK_OBJECT, TASK_SCENE


def _boxes(boxes: list[Box], color, fill: bool = True) -> rr.Boxes3D:
    return rr.Boxes3D(
        centers=[b.center_m for b in boxes],
        half_sizes=[b.half_size_m for b in boxes],
        quaternions=[
            rr.Quaternion(xyzw=[0.0, 0.0, np.sin(b.yaw_rad / 2), np.cos(b.yaw_rad / 2)])
            for b in boxes
        ],
        colors=[color],
        fill_mode=rr.components.FillMode.Solid if fill else rr.components.FillMode.MajorWireframe,
    )


def log_scene(task: str, seed: int) -> None:
    """The fixed part of the scene, static."""
    rr.log(f"{TASK_SCENE}/table", _boxes([TABLE_BOX], [140, 107, 77]), static=True)
    scene = layout(task, seed)
    if isinstance(scene, FreeMotionLayout):
        rr.log(
            f"{TASK_SCENE}/obstacles", _boxes(list(scene.obstacles), [90, 115, 190]), static=True
        )
        rr.log(
            f"{TASK_SCENE}/waypoints",
            rr.Points3D(
                scene.waypoints_m,
                radii=scene.waypoint_radius_m,
                colors=[[50, 200, 80, 90]],
                labels=[str(i + 1) for i in range(len(scene.waypoints_m))],
            ),
            static=True,
        )
    elif isinstance(scene, HandoverLayout):
        rr.log(f"{TASK_SCENE}/receiver_palm", _boxes([scene.palm], [230, 190, 160]), static=True)
        rr.log(
            f"{TASK_SCENE}/receiver_zone",
            _boxes([scene.zone], [50, 200, 80], fill=False),
            static=True,
        )
    elif isinstance(scene, PickAndPlaceLayout):
        rr.log(
            f"{TASK_SCENE}/target",
            rr.Points3D([scene.target_m], radii=scene.tolerance_m, colors=[[50, 200, 80]]),
            static=True,
        )


def log_object(state: TaskState) -> None:
    """The cube where the TaskState says it is (at the current time of the recording)."""
    if state.object_position_m is None or state.object_quaternion is None:
        return
    w, x, y, z = state.object_quaternion
    rr.log(
        TASK_OBJECT,
        rr.Boxes3D(
            centers=[state.object_position_m],
            half_sizes=[[CUBE_EDGE_M / 2] * 3],
            quaternions=[rr.Quaternion(xyzw=[x, y, z, w])],
            colors=[[215, 40, 40]],
            fill_mode=rr.components.FillMode.Solid,
        ),
    )


def log_verdict(state: TaskState) -> None:
    level = {"success": "INFO", "failure": "ERROR"}.get(state.outcome.value, "DEBUG")
    rr.log(
        TASK_LOG,
        rr.TextLog(
            f"{state.task}: {state.outcome.value} {state.steps_done}/{state.steps_total} "
            f"at {state.elapsed_s:.2f} s: {state.detail}",
            level=level,
        ),
    )
