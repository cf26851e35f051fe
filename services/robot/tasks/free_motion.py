"""Free motion: the TCP visits every waypoint in order; any contact with the scene fails it.

A waypoint is reached when the TCP comes within ``waypoint_radius_m`` of it, and only the next
one counts (visiting them out of order does not). Any contact between a robot geom and a scene
geom (walls or table) fails the task at once; it is checked after every physics step, so that
even a graze of a few milliseconds counts.
"""

from __future__ import annotations

import mujoco
import numpy as np

from common.panda import TCP_FRAME
from common.task_layout import FreeMotionLayout
from schemas.messages import TaskOutcome
from services.robot.tasks.monitor import TaskMonitor, contact_pairs, robot_geoms


class FreeMotionMonitor(TaskMonitor):
    def __init__(self, model: mujoco.MjModel, layout: FreeMotionLayout, **kwargs):
        super().__init__(model, layout, **kwargs)
        self.steps_total = len(layout.waypoints_m)
        self._robot = robot_geoms(model)
        self._tcp = model.site(TCP_FRAME).id
        self.contact: tuple[str, str] | None = (
            None  # (robot geom's body, scene geom) of the first contact
        )
        self.contact_s: float | None = None

    def step(self, data: mujoco.MjData) -> None:
        if self.contact is not None or not data.ncon or self.start_s is None:
            return
        for g1, g2 in contact_pairs(data):
            r1, r2 = self._robot[g1], self._robot[g2]
            if r1 != r2:  # one robot geom, one scene geom (the robot's own contacts do not count)
                robot, scene = (g1, g2) if r1 else (g2, g1)
                m = self.model
                self.contact = (
                    m.body(int(m.geom_bodyid[robot])).name,
                    m.geom(int(scene)).name or f"geom {scene}",
                )
                self.contact_s = float(data.time)
                return

    def judge(self, data: mujoco.MjData, elapsed_s: float) -> tuple[TaskOutcome, str, float] | None:
        if self.contact is not None:
            robot, scene = self.contact
            return (
                TaskOutcome.FAILURE,
                f"contact: {robot} touched {scene}",
                self.contact_s - self.start_s,
            )
        tcp = data.site_xpos[self._tcp]
        waypoints = self.layout.waypoints_m
        if self.steps_done < len(waypoints):
            if np.linalg.norm(tcp - waypoints[self.steps_done]) <= self.layout.waypoint_radius_m:
                self.steps_done += 1
        if self.steps_done == len(waypoints):
            return TaskOutcome.SUCCESS, f"all {len(waypoints)} waypoints reached", elapsed_s
        return None

    def describe(self) -> str:
        return f"{self.steps_done}/{self.steps_total} waypoints"
