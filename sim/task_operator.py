"""The scripted operator's tasks (``sim --task NAME``): what to do, as a person would do it.

A task plan says where the TCP should go and when to squeeze, in the robot base frame Σ_MB, as a
displacement from the home TCP (where it is when the operator engages), against time from the
start of the operator's path (``sim.script.PATH_START_S``). The operator knows the
scene from its definition and the trial's seed (``common.task_layout``), as a person
would see it; there is no other feedback (no vision), so the plan is open loop.

Human-like motion:

- each reach is a minimum-jerk stroke (Flash & Hogan 1985) whose duration grows with its length
  (``REACH``: 0.45 s + 0.35 m/s for transport moves, ``FINE``: 0.5 s + 0.15 m/s for the last
  centimetres onto an object or a mark, which people make slowly);
- a via point (over a wall) is passed without stopping: the next stroke starts before the
  previous one ends (``VIA_OVERLAP`` of its duration);
- after each reach, and after each squeeze or release, a reaction delay of 0.2-0.4 s (uniform);
- the grip is held from the squeeze until the release; after squeezing the operator waits
  ``GRASP_WAIT_S`` for the gripper to close, after releasing ``RELEASE_WAIT_S`` for it to open,
  as they would wait to see it;
- the gripper's yaw follows the cube's (a haptic stylus turns it; with the armbands the yaw comes
  with the arm, see ``common.task_layout``).

Interfaces map the plan to the operator's input: ``armband_script`` divides it by the mapping
scale (the sync's ``--scale``) to a wrist displacement; the haptic device (``sim/haptic.py``)
does the same for its stylus.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from common.arm_model import ArmModel, ArmSide
from common.panda import HOME_Q, TCP_FRAME, load_pinocchio_arm
from common.task_layout import (
    ARC_CENTER_XY_M,
    TASKS,
    Box,
    FreeMotionLayout,
    HandoverLayout,
    Layout,
    PickAndPlaceLayout,
    layout,
)
from sim.haptic import HAPTIC_SCALE, HapticOperator
from sim.paths import min_jerk
from sim.script import FIST_END_S, PATH_START_S, REST_END_S, START_BOX_M, OperatorScript
from sim.virtual import VirtualOperator

#: Reach duration = base + length / speed: (base [s], speed [m/s]).
REACH = (0.45, 0.35)
FINE = (0.5, 0.15)
REACTION_S = (0.2, 0.4)
VIA_OVERLAP = 0.3
#: From the squeeze's onset to lifting: EMG decision (~0.3 s) + the gripper closing [s].
GRASP_WAIT_S = 0.9
#: From relaxing to moving away: EMG decision + the gripper opening [s].
RELEASE_WAIT_S = 0.7
#: Wait after engaging before the first move [s].
START_WAIT_S = 0.6
#: TCP above the cube's centre when grasping, and above its resting height when letting go [m].
GRASP_ABOVE_CENTRE_M = 0.005
RELEASE_ABOVE_REST_M = 0.004
#: Approach and lift heights above the grasp [m]; clearance of a via point over a wall [m].
APPROACH_M = 0.08
LIFT_M = 0.10
OVER_WALL_M = 0.10
#: Half length of the hand (along the fingers' axis) and a centimetre: a wall's footprint grown by
#: this is where the hand must be above the wall [m].
WALL_MARGIN_M = 0.11


@dataclass(frozen=True)
class Stroke:
    """One minimum-jerk submovement of the TCP (and of the gripper's yaw)."""

    start_s: float
    duration_s: float
    delta_m: np.ndarray  # [m, Σ_MB]
    delta_yaw_rad: float = 0.0


@dataclass(frozen=True)
class TaskPlan:
    """TCP displacement from home [m, Σ_MB], gripper yaw [rad] and grip against path time [s]."""

    task: str
    strokes: tuple[Stroke, ...]
    grip_intervals: tuple[tuple[float, float], ...]  # [squeeze, release) [s]
    duration_s: float
    waypoints_m: tuple[np.ndarray, ...] = field(default=())  # the TCP displacement at each stop

    def _progress(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        starts = np.array([s.start_s for s in self.strokes])
        durations = np.array([s.duration_s for s in self.strokes])
        return min_jerk((t[:, None] - starts[None]) / durations[None])

    def displacement(self, t_s) -> np.ndarray:
        """(n, 3) TCP displacement from the home TCP [m] at path times ``t_s``."""
        return self._progress(t_s) @ np.array([s.delta_m for s in self.strokes])

    def yaw(self, t_s) -> np.ndarray:
        """(n,) yaw of the gripper about the vertical from its home yaw [rad]."""
        return self._progress(t_s) @ np.array([s.delta_yaw_rad for s in self.strokes])

    def grip(self, t_s) -> np.ndarray:
        """(n,) True while the operator squeezes."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        closed = np.zeros(len(t), dtype=bool)
        for on, off in self.grip_intervals:
            closed |= (t >= on) & (t < off)
        return closed


class _PlanBuilder:
    """Appends strokes, waits and grip changes to a plan, one after the other."""

    def __init__(self, home_tcp_m: np.ndarray, rng: np.random.Generator):
        self.home = np.asarray(home_tcp_m, dtype=float)
        self.rng = rng
        self.t = START_WAIT_S
        self.position = self.home.copy()
        self.yaw = 0.0
        self.strokes: list[Stroke] = []
        self.stops: list[np.ndarray] = []
        self.grips: list[tuple[float, float]] = []
        self._squeeze_s: float | None = None

    def react(self) -> None:
        self.t += self.rng.uniform(*REACTION_S)

    def reach(
        self, target_m, profile=REACH, yaw_rad: float | None = None, via: bool = False
    ) -> None:
        """A stroke to ``target_m`` [m, Σ_MB]; ``via``: do not stop there
        (the next one overlaps)."""
        target = np.asarray(target_m, dtype=float)
        delta = target - self.position
        base, speed = profile
        duration = base + float(np.linalg.norm(delta)) / speed
        turn = 0.0 if yaw_rad is None else yaw_rad - self.yaw
        self.strokes.append(Stroke(self.t, duration, delta, turn))
        self.position, self.yaw = target, self.yaw + turn
        if via:
            self.t += duration * (1.0 - VIA_OVERLAP)
        else:
            self.t += duration
            self.stops.append(target - self.home)
            self.react()

    def squeeze(self) -> None:
        self._squeeze_s = self.t
        self.t += GRASP_WAIT_S
        self.react()

    def release(self) -> None:
        self.grips.append((self._squeeze_s, self.t))
        self._squeeze_s = None
        self.t += RELEASE_WAIT_S
        self.react()

    def plan(self, task: str) -> TaskPlan:
        return TaskPlan(task, tuple(self.strokes), tuple(self.grips), self.t, tuple(self.stops))


def _grasp(b: _PlanBuilder, cube_position_m: np.ndarray, cube_yaw_rad: float) -> None:
    """Approach the cube from above (turning the gripper to its yaw), squeeze, lift."""
    grasp = cube_position_m + [0.0, 0.0, GRASP_ABOVE_CENTRE_M]
    b.reach(grasp + [0.0, 0.0, APPROACH_M], yaw_rad=cube_yaw_rad)
    b.reach(grasp, FINE)
    b.squeeze()
    b.reach(grasp + [0.0, 0.0, LIFT_M])


def _put_down(b: _PlanBuilder, cube_centre_m: np.ndarray) -> None:
    """Bring the held cube's centre above ``cube_centre_m``, lower it there, let go, move up."""
    release = cube_centre_m + [0.0, 0.0, GRASP_ABOVE_CENTRE_M + RELEASE_ABOVE_REST_M]
    b.reach(release + [0.0, 0.0, LIFT_M])
    b.reach(release, FINE)
    b.release()
    b.reach(release + [0.0, 0.0, LIFT_M])


def over_walls(
    a_m: np.ndarray, b_m: np.ndarray, walls, margin_m: float = WALL_MARGIN_M
) -> list[np.ndarray]:
    """Via points taking the straight move a-b over every wall it would pass, in the order met.

    A wall's footprint grown by ``margin_m`` (the hand's reach around the TCP) is where the hand
    must be high: the move rises to OVER_WALL_M above the wall's top where it enters that
    footprint and stays there to where it leaves it.
    """
    s = np.linspace(0.0, 1.0, 201)
    points = a_m[None] + s[:, None] * (b_m - a_m)[None]
    crossings = []
    for wall in walls:
        grown = Box(wall.center_m, wall.half_size_m + [margin_m, margin_m, 0.0], wall.yaw_rad)
        inside = [i for i, p in enumerate(points) if grown.contains([p[0], p[1], wall.center_m[2]])]
        if inside:
            top = wall.center_m[2] + wall.half_size_m[2] + OVER_WALL_M
            crossings.append(
                (inside[0], [np.array([*points[i][:2], top]) for i in (inside[0], inside[-1])])
            )
    return [via for _, vias in sorted(crossings, key=lambda c: c[0]) for via in vias]


def plan_free_motion(scene: FreeMotionLayout, b: _PlanBuilder) -> None:
    for point in scene.waypoints_m:
        for via in over_walls(b.position, point, scene.obstacles):
            b.reach(via, via=True)
        b.reach(point)


def plan_handover(scene: HandoverLayout, b: _PlanBuilder) -> None:
    _grasp(b, scene.cube.position_m, scene.cube.yaw_rad)
    palm_top = scene.palm.center_m + [0.0, 0.0, scene.palm.half_size_m[2]]
    _put_down(b, palm_top + [0.0, 0.0, scene.cube.edge_m / 2])


def plan_pick_and_place(scene: PickAndPlaceLayout, b: _PlanBuilder) -> None:
    _grasp(b, scene.cube.position_m, scene.cube.yaw_rad)
    _put_down(b, np.array([scene.target_m[0], scene.target_m[1], scene.cube.position_m[2]]))


_PLANNERS = {
    "free_motion": plan_free_motion,
    "handover": plan_handover,
    "pick_and_place": plan_pick_and_place,
}
assert tuple(_PLANNERS) == TASKS


def plan_task(scene: Layout, home_tcp_m: np.ndarray, rng: np.random.Generator) -> TaskPlan:
    """The operator's plan for the layout ``scene``, starting at the home TCP; ``rng`` draws the
    reaction delays."""
    builder = _PlanBuilder(home_tcp_m, rng)
    _PLANNERS[scene.task](scene, builder)
    return builder.plan(scene.task)


def home_tcp_m() -> np.ndarray:
    """The robot's TCP at its home pose [m, Σ_MB] (common.panda.HOME_Q), where a plan starts."""
    model = load_pinocchio_arm()
    data = model.createData()
    pin.framesForwardKinematics(model, data, HOME_Q)
    return data.oMf[model.getFrameId(TCP_FRAME)].translation.copy()


def make_plan(task: str, seed: int) -> TaskPlan:
    """The plan of trial ``seed`` of ``task``
    (its layout and reaction delays follow from the seed)."""
    return plan_task(
        layout(task, seed), home_tcp_m(), np.random.default_rng([TASKS.index(task), seed, 1])
    )


# -- the armband interface ---------------------------------------------------------------------
#: Height of the operator's wrist above the shoulder when they engage [m]: forearm raised in
#: front of the chest. The wrist's x and y put the shoulder over ARC_CENTER_XY_M (see the layout).
START_WRIST_Z_M = 0.05


def armband_start_m(home_tcp: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Where the operator's wrist is when engaging [m, Σ_S]: the home TCP maps to it."""
    return np.array([*((home_tcp[:2] - ARC_CENTER_XY_M) / scale), START_WRIST_Z_M])


@dataclass(frozen=True)
class PlanPath:
    """A plan as the operator's path (``sim.paths.WristPath``): divided by the scale."""

    plan: TaskPlan
    scale: float = 1.0

    @property
    def duration_s(self) -> float:
        return self.plan.duration_s

    def displacement(self, t_s) -> np.ndarray:
        return self.plan.displacement(t_s) / self.scale


@dataclass(frozen=True)
class TaskOperatorScript(OperatorScript):
    """The virtual operator's script (calibration, engage) with a task plan as its path and grip."""

    def grip_intent(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        calibration = (t >= REST_END_S) & (t < FIST_END_S)
        return calibration | self.path.plan.grip(t - PATH_START_S)


def armband_script(arm: ArmModel, plan: TaskPlan, scale: float = 1.0) -> TaskOperatorScript:
    """The wrist script performing ``plan`` through the armbands at mapping ``scale``."""
    start = armband_start_m(home_tcp_m(), scale)
    script = TaskOperatorScript(arm, PlanPath(plan, scale), start - START_BOX_M)
    script.check_reachable()
    return script


# -- the device performing a task --------------------------------------------------------------
INTERFACES = ("armband", "haptic")


def task_device(
    task: str,
    interface: str,
    arm: ArmModel,
    profile: str,
    seed: int,
    scale: float | None = None,
    arm_side: ArmSide = "right",
):
    """``sim --task``: the virtual operator (armbands) or the haptic device performing trial
    ``seed`` of ``task``; ``scale`` is the mapping's (default: 1 for the armbands, 100 haptic)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASKS)}")
    plan = make_plan(task, seed)
    if interface == "armband":
        return VirtualOperator(
            armband_script(arm, plan, scale or 1.0), profile, seed, arm_side=arm_side
        )
    if interface == "haptic":
        return HapticOperator(plan, scale or HAPTIC_SCALE, seed)
    raise ValueError(f"unknown interface {interface!r}; choose from {', '.join(INTERFACES)}")
