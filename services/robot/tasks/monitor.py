"""What every task's success detector shares: the task clock, the time-out, contacts, the cube.

A detector watches a MuJoCo simulation of its scene and decides, without I/O:

    monitor.step(data)                  # after every physics step (cheap: contacts that matter)
    progress = monitor.update(data, engaged)   # whenever a verdict is wanted (the node: 100 Hz)

The task clock starts at the first ``update`` with ``engaged`` (the operator closed the clutch)
and runs on simulation time (``data.time``). A verdict is final: once SUCCESS or FAILURE, the
monitor reports it unchanged. Running past ``time_limit_s`` is a FAILURE ("time-out").
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np

from common.task_layout import CUBE, TABLE_TOP_Z_M, TIME_LIMIT_S, Layout
from schemas.messages import TaskOutcome

ROBOT_BODY_PREFIX = "panda_"
FINGER_BODIES = ("panda_leftfinger", "panda_rightfinger")
#: Fingers off the cube for this long: it has been released [s].
RELEASE_S = 0.2
#: A verdict on a resting object needs its conditions to hold this long [s].
HOLD_S = 0.25
#: Speed below which an object is at rest [m/s].
REST_SPEED_M_S = 0.02
#: The cube's centre this far above its resting height: it has been lifted [m].
LIFT_M = 0.02
#: The cube's centre this far below the table top: it fell off the table [m].
FELL_M = 0.05


@dataclass(frozen=True)
class TaskProgress:
    """A detector's verdict at one instant."""

    outcome: TaskOutcome
    steps_done: int
    steps_total: int
    elapsed_s: float  # since the first engage [s of simulation time]
    completion_time_s: float | None  # engage to the verdict, once final [s]
    detail: str
    object_position_m: np.ndarray | None = None
    object_quaternion: np.ndarray | None = None  # (w, x, y, z)

    @property
    def final(self) -> bool:
        return self.outcome in (TaskOutcome.SUCCESS, TaskOutcome.FAILURE)


def robot_geoms(model: mujoco.MjModel, bodies: tuple[str, ...] | None = None) -> np.ndarray:
    """Colliding geoms of the robot (every ``panda_*`` body, or just ``bodies``), as a mask
    (ngeom,)."""
    mask = np.zeros(model.ngeom, dtype=bool)
    for g in range(model.ngeom):
        name = model.body(int(model.geom_bodyid[g])).name
        wanted = name in bodies if bodies is not None else name.startswith(ROBOT_BODY_PREFIX)
        mask[g] = wanted and (model.geom_contype[g] or model.geom_conaffinity[g])
    return mask


def contact_pairs(data: mujoco.MjData) -> np.ndarray:
    """(ncon, 2) geom ids of the current contacts."""
    return data.contact.geom[: data.ncon] if data.ncon else np.empty((0, 2), dtype=int)


class Hold:
    """Whether a condition has held for ``duration_s`` without a break; remembers since when."""

    def __init__(self, duration_s: float):
        self.duration_s = duration_s
        self.since: float | None = None

    def update(self, condition: bool, t_s: float) -> bool:
        if not condition:
            self.since = None
            return False
        if self.since is None:
            self.since = t_s
        return t_s - self.since >= self.duration_s


class TaskMonitor(ABC):
    """The clock, the time-out and the final verdict; subclasses judge their task in ``judge``."""

    steps_total: int = 0

    def __init__(self, model: mujoco.MjModel, layout: Layout, time_limit_s: float = TIME_LIMIT_S):
        self.model = model
        self.layout = layout
        self.time_limit_s = time_limit_s
        self.start_s: float | None = None
        self.steps_done = 0
        self._final: TaskProgress | None = None

    @property
    def task(self) -> str:
        return self.layout.task

    def step(self, data: mujoco.MjData) -> None:
        """After every physics step; nothing by default."""
        return  # an optional hook: a no-op unless a subclass overrides it

    def update(self, data: mujoco.MjData, engaged: bool) -> TaskProgress:
        if self._final is not None:
            return self._final
        if self.start_s is None:
            if not engaged:
                return self._progress(
                    TaskOutcome.WAITING, data, 0.0, "waiting for the operator to engage"
                )
            self.start_s = float(data.time)
        elapsed = float(data.time) - self.start_s
        verdict = self.judge(data, elapsed)
        if verdict is None and elapsed > self.time_limit_s:
            verdict = (
                TaskOutcome.FAILURE,
                f"time-out after {self.time_limit_s:g} s ({self.describe()})",
                elapsed,
            )
        if verdict is None:
            return self._progress(TaskOutcome.RUNNING, data, elapsed, self.describe())
        outcome, detail, at_s = verdict
        self._final = self._progress(outcome, data, elapsed, detail, completion_s=at_s)
        return self._final

    @abstractmethod
    def judge(self, data: mujoco.MjData, elapsed_s: float) -> tuple[TaskOutcome, str, float] | None:
        """(outcome, detail, completion time [s from engage]) once decided, else None."""

    def describe(self) -> str:
        """The progress so far, in words."""
        return f"{self.steps_done}/{self.steps_total} steps"

    def object_pose(self, data: mujoco.MjData) -> tuple[np.ndarray | None, np.ndarray | None]:
        return None, None

    def _progress(
        self,
        outcome: TaskOutcome,
        data: mujoco.MjData,
        elapsed: float,
        detail: str,
        completion_s: float | None = None,
    ) -> TaskProgress:
        position, quaternion = self.object_pose(data)
        return TaskProgress(
            outcome,
            self.steps_done,
            self.steps_total,
            elapsed,
            completion_s,
            detail,
            position,
            quaternion,
        )


class CubeTaskMonitor(TaskMonitor):
    """Tasks that move the cube: where it is, whether the fingers hold it, whether it was lifted."""

    def __init__(self, model: mujoco.MjModel, layout: Layout, time_limit_s: float = TIME_LIMIT_S):
        super().__init__(model, layout, time_limit_s)
        self._cube_body = model.body(CUBE).id
        self._cube_geom = model.geom(CUBE).id
        self._cube_dof = model.jnt_dofadr[model.joint(CUBE).id]
        self._finger = robot_geoms(model, FINGER_BODIES)
        self.rest_z_m = TABLE_TOP_Z_M + layout.cube.edge_m / 2
        self.lifted = False
        self._released = Hold(RELEASE_S)

    def object_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        return data.xpos[self._cube_body].copy(), data.xquat[self._cube_body].copy()

    def cube_speed(self, data: mujoco.MjData) -> float:
        """Linear speed of the cube's centre [m/s] (a free joint's first three dofs)."""
        return float(np.linalg.norm(data.qvel[self._cube_dof : self._cube_dof + 3]))

    def fingers_touch_cube(self, data: mujoco.MjData) -> bool:
        pairs = contact_pairs(data)
        if not len(pairs):
            return False
        cube = (pairs == self._cube_geom).any(axis=1)
        return bool((cube & self._finger[pairs].any(axis=1)).any())

    def judge(self, data: mujoco.MjData, elapsed_s: float) -> tuple[TaskOutcome, str, float] | None:
        position, _ = self.object_pose(data)
        if position[2] < TABLE_TOP_Z_M - FELL_M:
            return TaskOutcome.FAILURE, "the cube fell off the table", elapsed_s
        touching = self.fingers_touch_cube(data)
        if not self.lifted and touching and position[2] > self.rest_z_m + LIFT_M:
            self.lifted = True
            self.steps_done = max(self.steps_done, 1)
        released = self.lifted and self._released.update(not touching, elapsed_s)
        return self.judge_cube(data, elapsed_s, released)

    @abstractmethod
    def judge_cube(
        self, data: mujoco.MjData, elapsed_s: float, released: bool
    ) -> tuple[TaskOutcome, str, float] | None:
        """The task's own verdict; ``released``: lifted before,
        and no finger has touched it for RELEASE_S."""
