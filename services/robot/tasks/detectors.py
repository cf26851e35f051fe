"""The detector of each task, by name: ``make_monitor(model, layout)`` for a compiled scene."""

from __future__ import annotations

import mujoco

from common.task_layout import TASKS, Layout
from services.robot.tasks.free_motion import FreeMotionMonitor
from services.robot.tasks.handover import HandoverMonitor
from services.robot.tasks.monitor import TaskMonitor
from services.robot.tasks.pick_and_place import PickAndPlaceMonitor

MONITORS: dict[str, type[TaskMonitor]] = {
    "free_motion": FreeMotionMonitor,
    "handover": HandoverMonitor,
    "pick_and_place": PickAndPlaceMonitor,
}
assert tuple(MONITORS) == TASKS


def make_monitor(model: mujoco.MjModel, layout: Layout, **kwargs) -> TaskMonitor:
    """The detector of ``layout.task`` for ``model`` (its scene, compiled)."""
    return MONITORS[layout.task](model, layout, **kwargs)
