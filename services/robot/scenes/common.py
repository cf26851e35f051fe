"""Scene pieces shared by the task scenes: the table, a graspable cube, obstacles and markers.

Bodies and geoms are named as ``common.task_layout`` says, for the detectors. Markers
(waypoints, targets, zones) are sites: they are drawn but never collide.
"""

from __future__ import annotations

import mujoco
import numpy as np

from common.task_layout import CUBE, CUBE_MASS_KG, TABLE, TABLE_BOX, Box, CubePose

#: Cube friction: sliding, torsional [m], rolling [m]. Torsional friction (condim 4) stops a
#: cube held in a two-finger pinch from swinging about the pinch axis.
CUBE_FRICTION = (1.0, 0.02, 0.0001)


def _quat_z(yaw_rad: float) -> list[float]:
    """(w, x, y, z) of a rotation by ``yaw_rad`` about z."""
    return [float(np.cos(yaw_rad / 2)), 0.0, 0.0, float(np.sin(yaw_rad / 2))]


def add_table(spec: mujoco.MjSpec) -> None:
    """The table (TABLE_BOX), its top at TABLE_TOP_Z_M."""
    add_box(spec, TABLE, TABLE_BOX, (0.55, 0.42, 0.30, 1.0))


def add_cube(spec: mujoco.MjSpec, pose: CubePose) -> None:
    """A free cube of ``pose.edge_m`` resting at ``pose``."""
    body = spec.worldbody.add_body(name=CUBE, pos=list(pose.position_m), quat=_quat_z(pose.yaw_rad))
    body.add_freejoint(name=CUBE)
    half = pose.edge_m / 2
    body.add_geom(
        name=CUBE,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half] * 3,
        mass=CUBE_MASS_KG,
        condim=4,
        friction=list(CUBE_FRICTION),
        rgba=[0.85, 0.15, 0.15, 1.0],
    )


def add_box(spec: mujoco.MjSpec, name: str, box: Box, rgba) -> None:
    """A fixed, colliding box (an obstacle, the receiver's hand)."""
    spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=list(box.center_m),
        size=list(box.half_size_m),
        quat=_quat_z(box.yaw_rad),
        rgba=list(rgba),
    )


def add_box_marker(spec: mujoco.MjSpec, name: str, box: Box, rgba) -> None:
    """A drawn, non-colliding box (a zone)."""
    spec.worldbody.add_site(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=list(box.center_m),
        size=list(box.half_size_m),
        quat=_quat_z(box.yaw_rad),
        rgba=list(rgba),
    )


def add_sphere_marker(spec: mujoco.MjSpec, name: str, position_m, radius_m: float, rgba) -> None:
    spec.worldbody.add_site(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        pos=list(position_m),
        size=[radius_m, 0.0, 0.0],
        rgba=list(rgba),
    )


def add_disc_marker(spec: mujoco.MjSpec, name: str, position_m, radius_m: float, rgba) -> None:
    """A flat disc on a surface (a target mark), 1 mm thick."""
    spec.worldbody.add_site(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        pos=list(np.asarray(position_m) + [0.0, 0.0, 0.0005]),
        size=[radius_m, 0.0005, 0.0],
        rgba=list(rgba),
    )
