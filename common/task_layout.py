"""Where things are in the three task scenes (paper Sec. IV): pure geometry, randomised per seed.

Frame: the robot base Σ_MB (x forward, y left, z up, metres). The robot stands on the floor
next to a table whose top is :data:`TABLE_TOP_Z_M` high, about 15 cm below the TCP's home
height, so that reaching an object on the table takes a natural arm motion at scale 1.

The objects lie on arcs around the vertical through :data:`ARC_CENTER_XY_M`, the point the
operator's shoulder corresponds to when they engage from their start pose (the wrist maps to
the home TCP). The armband maps the forearm's orientation to the gripper's; moving the wrist
along such an arc only turns the whole arm about the vertical, so a cube carried from one point
of an arc to another arrives as upright as it left, and each cube faces the arc's centre so that
the turned gripper meets it square. (A haptic stylus turns the gripper directly.)

Each task layout is a function of a seed (``layout(task, seed)``): the cube and its destination
lie anywhere over the reachable part of the table on their side, 10-50° either side of the
operator's straight-ahead and at 0.40-0.52 m from the arc centre (reaching them turns the forearm
by up to 50°, which the armbands turn the gripper by), the cube yawed up to ±12° from facing the
arc centre (as a person would put it down, roughly facing them) and 4.5-5.5 cm across. The layouts
are used by the scene builders (``services.robot.scenes``), the success detectors
(``services.robot.tasks``) and the scripted operator (``sim.task_operator``), who knows them from
the scene definition, as a person would see them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TASKS = ("free_motion", "handover", "pick_and_place")
#: Names the scenes give the things the detectors look for.
TABLE = "table"
CUBE = "cube"
OBSTACLE_PREFIX = "obstacle_"

TABLE_TOP_Z_M = 0.34
#: Table top extent (x from, x to, half width in y) [m].
TABLE_X_M = (0.18, 0.78)
TABLE_HALF_Y_M = 0.50
#: Centre of the arcs the objects lie on [m, Σ_MB]; see the module docstring.
ARC_CENTER_XY_M = np.array([-0.068, 0.0])
#: Edge of the cube [m] (the Panda's fingers open to 8 cm).
CUBE_EDGE_M = 0.05
CUBE_MASS_KG = 0.1
#: Longest time from engage to success [s]; later is a failure ("time-out").
TIME_LIMIT_S = 60.0
#: Where the cube and its destination are drawn: angle from straight ahead [deg] (mirrored on
#: the other side), radius around the arc centre [m],
#: cube yaw from facing the centre [deg], edge [m].
OBJECT_ANGLE_DEG = (10.0, 50.0)
OBJECT_RADIUS_M = (0.40, 0.52)
CUBE_YAW_SPREAD_DEG = 12.0
CUBE_EDGE_RANGE_M = (0.045, 0.055)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box (obstacle or zone): centre and half sizes [m, Σ_MB],
    yaw about z [rad]."""

    center_m: np.ndarray
    half_size_m: np.ndarray
    yaw_rad: float = 0.0

    def contains(self, point_m) -> bool:
        """Whether ``point_m`` lies inside (in the box's own yawed frame)."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        d = np.asarray(point_m, dtype=float) - self.center_m
        local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
        return bool(np.all(np.abs(local) <= self.half_size_m))


#: The table, standing on the floor.
TABLE_BOX = Box(
    np.array([(TABLE_X_M[0] + TABLE_X_M[1]) / 2, 0.0, TABLE_TOP_Z_M / 2]),
    np.array([(TABLE_X_M[1] - TABLE_X_M[0]) / 2, TABLE_HALF_Y_M, TABLE_TOP_Z_M / 2]),
)


@dataclass(frozen=True)
class CubePose:
    """A cube resting on the table: centre [m, Σ_MB], yaw about z [rad] and edge [m]."""

    position_m: np.ndarray
    yaw_rad: float
    edge_m: float = CUBE_EDGE_M


@dataclass(frozen=True)
class FreeMotionLayout:
    """Reach ``waypoints_m`` ((k, 3), in order) with the TCP, within ``waypoint_radius_m`` of
    each, without touching any obstacle (walls standing on the table) or the table."""

    waypoints_m: np.ndarray
    waypoint_radius_m: float
    obstacles: tuple[Box, ...]
    task: str = "free_motion"


@dataclass(frozen=True)
class HandoverLayout:
    """Grasp the cube and release it inside ``zone`` (above the receiver's open hand ``palm``)."""

    cube: CubePose
    palm: Box
    zone: Box
    task: str = "handover"


@dataclass(frozen=True)
class PickAndPlaceLayout:
    """Grasp the cube and put it down upright on ``target_m`` (a mark on the table)."""

    cube: CubePose
    target_m: np.ndarray  # centre of the mark, on the table top [m]
    tolerance_m: float = 0.02  # horizontal distance cube centre - mark centre [m]
    max_tilt_deg: float = 10.0  # angle between the cube's z axis and the vertical [deg]
    task: str = "pick_and_place"


Layout = FreeMotionLayout | HandoverLayout | PickAndPlaceLayout


def arc_point(angle_deg: float, radius_m: float, z_m: float) -> np.ndarray:
    """The point at ``angle_deg`` (from +x, towards +y) and ``radius_m`` around the arc centre."""
    a = np.radians(angle_deg)
    return np.array(
        [ARC_CENTER_XY_M[0] + radius_m * np.cos(a), ARC_CENTER_XY_M[1] + radius_m * np.sin(a), z_m]
    )


def _object_place(rng: np.random.Generator, side: float) -> tuple[float, float]:
    """(angle [deg], radius [m]) of an object on the left (side +1) or right (-1) of the table."""
    return side * rng.uniform(*OBJECT_ANGLE_DEG), rng.uniform(*OBJECT_RADIUS_M)


def _cube(rng: np.random.Generator, side: float = 1.0) -> CubePose:
    angle, radius = _object_place(rng, side)
    edge = rng.uniform(*CUBE_EDGE_RANGE_M)
    position = arc_point(angle, radius, TABLE_TOP_Z_M + edge / 2)
    # roughly facing the arc centre, as it was put down
    yaw = np.radians(angle + rng.uniform(-CUBE_YAW_SPREAD_DEG, CUBE_YAW_SPREAD_DEG))
    return CubePose(position, float(yaw), float(edge))


#: Free motion: the wall dividing the table's left and right halves [m] (centre x, half length
#: in x, height); the waypoints either side of it (x, |y|, height above the table), then up.
WALL_X_M = (0.405, 0.06)
WALL_HEIGHT_M = 0.14
SIDE_WAYPOINT_M = (0.36, 0.18, 0.08)
FINAL_WAYPOINT_M = (0.30, 0.0, 0.18)


def free_motion_layout(rng: np.random.Generator) -> FreeMotionLayout:
    """Left of the wall, over it to the right, then up above its near end."""
    x, y, h = SIDE_WAYPOINT_M
    z = TABLE_TOP_Z_M + h
    fx, fy, fh = FINAL_WAYPOINT_M
    waypoints = np.array([[x, y, z], [x, -y, z], [fx, fy, TABLE_TOP_Z_M + fh]])
    waypoints += rng.uniform(-0.03, 0.03, waypoints.shape)
    wall = Box(
        np.array([WALL_X_M[0], 0.0, TABLE_TOP_Z_M + WALL_HEIGHT_M / 2]),
        np.array([WALL_X_M[1], 0.01, WALL_HEIGHT_M / 2]),
    )
    return FreeMotionLayout(waypoints, 0.025, (wall,))


def handover_layout(rng: np.random.Generator) -> HandoverLayout:
    cube = _cube(rng)
    angle, radius = _object_place(rng, -1.0)
    palm_top = arc_point(angle, min(radius, 0.48), TABLE_TOP_Z_M + 0.14 + rng.uniform(-0.02, 0.02))
    # the receiver's open hand, 14 cm above the table, facing the arc centre
    palm = Box(
        palm_top - np.array([0.0, 0.0, 0.005]),
        np.array([0.06, 0.05, 0.005]),
        float(np.radians(angle)),
    )
    zone = Box(palm_top + np.array([0.0, 0.0, 0.05]), np.array([0.07, 0.07, 0.05]), palm.yaw_rad)
    return HandoverLayout(cube, palm, zone)


def pick_and_place_layout(rng: np.random.Generator) -> PickAndPlaceLayout:
    cube = _cube(rng)
    angle, radius = _object_place(rng, -1.0)
    target = arc_point(angle, radius, TABLE_TOP_Z_M)
    return PickAndPlaceLayout(cube, target)


_BUILDERS = {
    "free_motion": free_motion_layout,
    "handover": handover_layout,
    "pick_and_place": pick_and_place_layout,
}


def layout(task: str, seed: int = 0) -> Layout:
    """The layout of ``task`` for trial ``seed`` (the same seed gives the same layout)."""
    if task not in _BUILDERS:
        raise ValueError(f"unknown task {task!r}; choose from {', '.join(TASKS)}")
    return _BUILDERS[task](np.random.default_rng([TASKS.index(task), seed]))
