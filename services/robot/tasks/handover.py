"""Handover: the cube, lifted from the table, is let go inside the receiver's zone and stays there.

Steps: (1) lifted (the fingers touch it and it is LIFT_M above its resting height); (2) released
inside the zone: no finger has touched it for RELEASE_S, its centre is inside the zone and it is
at rest, all for HOLD_S. The completion time is when that last hold began. Failure: the cube
falls off the table, or the time-out.
"""

from __future__ import annotations

import mujoco

from common.task_layout import HandoverLayout
from schemas.messages import TaskOutcome
from services.robot.tasks.monitor import HOLD_S, REST_SPEED_M_S, CubeTaskMonitor, Hold


class HandoverMonitor(CubeTaskMonitor):
    steps_total = 2

    def __init__(self, model: mujoco.MjModel, layout: HandoverLayout, **kwargs):
        super().__init__(model, layout, **kwargs)
        self._handed = Hold(HOLD_S)

    def judge_cube(
        self, data: mujoco.MjData, elapsed_s: float, released: bool
    ) -> tuple[TaskOutcome, str, float] | None:
        position, _ = self.object_pose(data)
        in_zone = self.layout.zone.contains(position)
        if self._handed.update(
            released and in_zone and self.cube_speed(data) < REST_SPEED_M_S, elapsed_s
        ):
            self.steps_done = 2
            return TaskOutcome.SUCCESS, "released in the receiver's hand", self._handed.since
        return None

    def describe(self) -> str:
        return "cube lifted" if self.lifted else "cube on the table"
