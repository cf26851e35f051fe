"""The robot node's task reporting (``robot --scene NAME``): a detector on the control thread, its
verdict published as TaskState by the state thread.

The control thread calls :meth:`TaskReporter.step` after every physics step and
:meth:`TaskReporter.judge` with each snapshot (so the detector sees consistent MuJoCo data and
nothing else touches it); the state thread calls :meth:`TaskReporter.publish`, which sends the
newest verdict at ``PUBLISH_HZ`` and at once when it changes, and logs every change.
"""

from __future__ import annotations

import time

import mujoco

from common.service import ServiceContext
from common.task_layout import Layout
from schemas.messages import TaskState
from services.robot.tasks.detectors import make_monitor
from services.robot.tasks.monitor import TaskProgress

PUBLISH_HZ = 10.0


class TaskReporter:
    def __init__(self, ctx: ServiceContext, model: mujoco.MjModel, layout: Layout, seed: int):
        self.ctx = ctx
        self.monitor = make_monitor(model, layout)
        self.seed = seed
        self._pub = ctx.bus.publisher(ctx.keys.task)
        self._progress: TaskProgress | None = None
        self._published: tuple | None = None  # (outcome, steps) last published
        self._last_publish_s = 0.0
        self._seq = 0
        ctx.log.info(
            "task %s (seed %d): time limit %g s", layout.task, seed, self.monitor.time_limit_s
        )

    # -- control thread ---------------------------------------------------------------------------
    def step(self, data: mujoco.MjData) -> None:
        self.monitor.step(data)

    def judge(self, data: mujoco.MjData, engaged: bool) -> None:
        self._progress = self.monitor.update(data, engaged)

    # -- state thread -----------------------------------------------------------------------------
    def publish(self) -> None:
        progress = self._progress
        if progress is None:
            return
        key = (progress.outcome, progress.steps_done)
        now = time.monotonic()
        if key == self._published and now - self._last_publish_s < 1.0 / PUBLISH_HZ:
            return
        if key != self._published:
            self.ctx.log.info(
                "task %s: %s, %d/%d (%s) at %.2f s",
                self.monitor.task,
                progress.outcome.value,
                progress.steps_done,
                progress.steps_total,
                progress.detail,
                progress.elapsed_s,
            )
        self._published, self._last_publish_s = key, now
        p, q = progress.object_position_m, progress.object_quaternion
        self._pub.put(
            TaskState(
                session=self.ctx.keys.session,
                seq=self._seq,
                source_ts_ns=time.time_ns(),
                task=self.monitor.task,
                scene_seed=self.seed,
                outcome=progress.outcome,
                steps_done=progress.steps_done,
                steps_total=progress.steps_total,
                elapsed_s=progress.elapsed_s,
                completion_time_s=progress.completion_time_s,
                detail=progress.detail[:256],
                object_position_m=None if p is None else tuple(float(v) for v in p),
                object_quaternion=None if q is None else tuple(float(v) for v in q),
            )
        )
        self._seq += 1
