"""Pick-and-place scene: the table, the cube and the target mark
(a disc of the tolerance's radius)."""

from __future__ import annotations

import mujoco

from common.task_layout import PickAndPlaceLayout
from services.robot.scenes.common import add_cube, add_disc_marker, add_table

TARGET = "target"


def build(spec: mujoco.MjSpec, layout: PickAndPlaceLayout) -> None:
    add_table(spec)
    add_cube(spec, layout.cube)
    add_disc_marker(spec, TARGET, layout.target_m, layout.tolerance_m, (0.2, 0.8, 0.3, 0.6))
