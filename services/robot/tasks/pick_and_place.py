"""Pick and place: the cube ends up on the target mark, within tolerance_m, upright, let go.

Steps: (1) lifted; (2) placed: released (no finger contact for RELEASE_S), resting on the table
(centre within 5 mm of its resting height, at rest), its centre within ``tolerance_m`` of the mark
horizontally and its z axis within ``max_tilt_deg`` of the vertical, all for HOLD_S. The
completion time is when that hold began. Failure: the cube falls off the table, or the time-out.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from common.task_layout import PickAndPlaceLayout
from schemas.messages import TaskOutcome
from services.robot.tasks.monitor import HOLD_S, REST_SPEED_M_S, CubeTaskMonitor, Hold

#: Resting on the table: the centre within this of its resting height [m].
ON_TABLE_M = 0.005


def tilt_deg(quaternion) -> float:
    """Angle between a body's z axis and the vertical [deg], from its (w, x, y, z) orientation."""
    z_axis = Rotation.from_quat(quaternion, scalar_first=True).apply([0.0, 0.0, 1.0])
    return float(np.degrees(np.arccos(np.clip(z_axis[2], -1.0, 1.0))))


class PickAndPlaceMonitor(CubeTaskMonitor):
    steps_total = 2

    def __init__(self, model: mujoco.MjModel, layout: PickAndPlaceLayout, **kwargs):
        super().__init__(model, layout, **kwargs)
        self._placed = Hold(HOLD_S)

    def placement_error(self, data: mujoco.MjData) -> tuple[float, float]:
        """Horizontal distance from the mark [m] and tilt [deg] of the cube now."""
        position, quaternion = self.object_pose(data)
        return float(np.linalg.norm(position[:2] - self.layout.target_m[:2])), tilt_deg(quaternion)

    def judge_cube(
        self, data: mujoco.MjData, elapsed_s: float, released: bool
    ) -> tuple[TaskOutcome, str, float] | None:
        position, _ = self.object_pose(data)
        distance, tilt = self.placement_error(data)
        resting = (
            abs(position[2] - self.rest_z_m) <= ON_TABLE_M
            and self.cube_speed(data) < REST_SPEED_M_S
        )
        ok = (
            released
            and resting
            and distance <= self.layout.tolerance_m
            and tilt <= self.layout.max_tilt_deg
        )
        if self._placed.update(ok, elapsed_s):
            self.steps_done = 2
            return (
                TaskOutcome.SUCCESS,
                f"placed {distance * 1000:.0f} mm from the mark, tilted {tilt:.1f}°",
                self._placed.since,
            )
        return None

    def describe(self) -> str:
        return "cube lifted" if self.lifted else "cube on the table"
