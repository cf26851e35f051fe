"""Free motion scene: the table, walls across the direct path, the waypoints as spheres."""

from __future__ import annotations

import mujoco

from common.task_layout import OBSTACLE_PREFIX, FreeMotionLayout
from services.robot.scenes.common import add_box, add_sphere_marker, add_table

WAYPOINT_PREFIX = "waypoint_"


def build(spec: mujoco.MjSpec, layout: FreeMotionLayout) -> None:
    add_table(spec)
    for i, wall in enumerate(layout.obstacles):
        add_box(spec, f"{OBSTACLE_PREFIX}{i}", wall, (0.35, 0.45, 0.75, 1.0))
    for i, point in enumerate(layout.waypoints_m):
        add_sphere_marker(
            spec, f"{WAYPOINT_PREFIX}{i}", point, layout.waypoint_radius_m, (0.2, 0.8, 0.3, 0.35)
        )
