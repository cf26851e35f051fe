"""MuJoCo scenes of the paper's three tasks, by name: ``scene(name, seed)`` -> a scene function
for :func:`common.panda.build_spec` (``python -m services.robot --scene pick_and_place``).

One file per task adds its bodies to the spec; where they go is ``common.task_layout``.
"""

from __future__ import annotations

from functools import partial

from common.panda import SceneFn
from common.task_layout import TASKS, Layout, layout
from services.robot.scenes import free_motion, handover, pick_and_place

#: Scene builder of each task: build(spec, layout).
BUILDERS = {
    "free_motion": free_motion.build,
    "handover": handover.build,
    "pick_and_place": pick_and_place.build,
}
assert tuple(BUILDERS) == TASKS


def scene(name: str, seed: int = 0) -> tuple[SceneFn, Layout]:
    """The scene function of task ``name`` for trial ``seed``, and the layout it builds."""
    task_layout = layout(name, seed)
    return partial(BUILDERS[name], layout=task_layout), task_layout
