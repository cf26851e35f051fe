"""A TCP pose that moves towards a goal with bounded speed and acceleration.

The commanded pose of the robot moves towards its goal: each tick its linear and angular
velocity change by at most ``accel × dt`` and stay below the speed limits, and they follow the
braking profile of the discrete motion (about √(2·a·d)), so the pose arrives at a goal of
distance d without overshoot. A target that jumps therefore produces a smooth motion, never a
jump of the robot. The pose is only ever set to where the robot already is (anti wind-up,
e-stop).
Positions in Σ_MB [m], rotations as 3×3 matrices, angular quantities as world-frame rotation
vectors [rad].

A tick of following (:func:`approach_step`) is one compiled call, for the reason the IK is
(services/robot/dls_kernel.py; measurements: docs/realtime.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from services.robot.dls_kernel import MATRIX, VECTOR, matmul, rotation_log, signatures


@dataclass(slots=True)
class AchievedPose:
    """The TCP pose (Σ_MB) the IK's joint command reached in the last tick, and whether the IK
    had to cut its step short (joint limit, step caps, singularity)."""

    position: np.ndarray  # [m]
    rotation: np.ndarray  # 3×3
    limited: bool = False


def _norm3(v: np.ndarray) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit(cache=True)
def stopping_speed(distance: float, a_max: float, dt: float) -> float:
    """Largest speed from which ticks of decelerating by a_max·dt stop within ``distance``.

    Stopping from n·a·dt covers a·dt²·n(n+1)/2 (position integrated with the new velocity), so
    n = (√(1 + 8d / (a·dt²)) − 1) / 2; for d ≫ a·dt² this is √(2·a·d) − a·dt/2.
    """
    step = a_max * dt
    return step * (math.sqrt(1.0 + 8.0 * distance / (step * dt)) - 1.0) / 2.0


@njit(cache=True)
def approach_velocity(
    error: np.ndarray,
    velocity: np.ndarray,
    goal_velocity: np.ndarray,
    v_max: float,
    a_max: float,
    dt: float,
) -> np.ndarray:
    """Next velocity towards a goal ``error`` away moving at ``goal_velocity``, from ``velocity``,
    within v_max and a_max.

    The desired velocity is the goal's plus, towards it, the largest relative speed that can still
    come to rest relative to the goal at the goal, reach it this tick (d / dt) and respect v_max; it
    is capped at v_max, and the change from the current velocity is clipped to a_max·dt. With the
    goal's velocity fed forward a moving goal is followed without the lag √(2·a·d) braking alone
    leaves (d = v²/2a behind at speed v).
    """
    ex, ey, ez = error[0], error[1], error[2]
    vx, vy, vz = velocity[0], velocity[1], velocity[2]
    distance = math.sqrt(ex * ex + ey * ey + ez * ez)
    gain = 0.0  # desired velocity = goal velocity + gain · error
    if distance > 1e-12:
        gain = min(v_max, stopping_speed(distance, a_max, dt), distance / dt) / distance
    dx, dy, dz = (
        goal_velocity[0] + gain * ex,
        goal_velocity[1] + gain * ey,
        goal_velocity[2] + gain * ez,
    )
    speed = math.sqrt(dx * dx + dy * dy + dz * dz)
    if speed > v_max:
        dx, dy, dz = dx * v_max / speed, dy * v_max / speed, dz * v_max / speed
    cx, cy, cz = dx - vx, dy - vy, dz - vz
    change = math.sqrt(cx * cx + cy * cy + cz * cz)
    if change > a_max * dt:
        shrink = a_max * dt / change
        cx, cy, cz = cx * shrink, cy * shrink, cz * shrink
    out = np.empty(3)
    out[0], out[1], out[2] = vx + cx, vy + cy, vz + cz
    return out


# Compiled at import (or loaded from numba's cache), never in a control tick: see dls_kernel.
@njit(signatures(MATRIX, VECTOR), cache=True)
def rotation_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` [rad] (Rodrigues; as pin.exp3)."""
    angle = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if angle < 1e-6:  # series: sin(θ)/θ and (1 − cos θ)/θ² to well below ε here
        a, b = 1.0 - angle * angle / 6.0, 0.5 - angle * angle / 24.0
    else:
        a, b = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    x, y, z = w[0], w[1], w[2]
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y
    R[1, 0], R[1, 1], R[1, 2] = b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x
    R[2, 0], R[2, 1], R[2, 2] = b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)
    return R


@njit(signatures(MATRIX, VECTOR, "rotation", VECTOR, VECTOR, "float64"), cache=True)
def integrate(position, rotation, velocity, angular_velocity, dt):
    """The pose after one tick ``dt`` [s] at these velocities: a new (4, 3) array, the position,
    then the three rows of the rotation."""
    out = np.empty((4, 3))
    out[0] = position + velocity * dt
    w = angular_velocity
    if w[0] != 0.0 or w[1] != 0.0 or w[2] != 0.0:
        out[1:4] = matmul(rotation_exp(w * dt), rotation)
    else:
        out[1:4] = rotation
    return out


@njit(
    signatures(
        MATRIX,
        VECTOR,
        "rotation",
        VECTOR,
        VECTOR,
        VECTOR,
        "rotation",
        VECTOR,
        VECTOR,
        *["float64"] * 5,
    ),
    cache=True,
)
def approach_step(
    position,
    rotation,
    velocity,
    angular_velocity,
    goal_position,
    goal_rotation,
    goal_velocity,
    goal_angular_velocity,
    v_max,
    a_max,
    w_max,
    alpha_max,
    dt,
):
    """One tick of :meth:`LimitedPose.approach`, compiled (the same reason as the IK's,
    services/robot/dls_kernel.py): a new (7, 3) array, rows position, velocity, angular velocity,
    the three rows of the rotation, then [distance to the goal position [m], angle to the goal
    rotation [rad], 0] after the tick."""
    out = np.empty((7, 3))
    out[1] = approach_velocity(goal_position - position, velocity, goal_velocity, v_max, a_max, dt)
    error = np.empty(3)
    rotation_log(matmul(goal_rotation, rotation.T), error)
    out[2] = approach_velocity(error, angular_velocity, goal_angular_velocity, w_max, alpha_max, dt)
    pose = integrate(position, rotation, out[1], out[2], dt)
    out[0], out[3:6] = pose[0], pose[1:4]
    lag = goal_position - out[0]
    out[6, 0] = math.sqrt(lag[0] ** 2 + lag[1] ** 2 + lag[2] ** 2)
    cos_angle = (
        np.sum(goal_rotation * out[3:6]) - 1.0
    ) / 2.0  # from the trace of the relative rotation
    out[6, 1] = math.acos(max(-1.0, min(1.0, cos_angle)))
    out[6, 2] = 0.0
    return out


_ZERO3 = np.zeros(3)


def braking_velocity(velocity: np.ndarray, decel: float, dt: float) -> np.ndarray:
    """Velocity after one tick of braking at ``decel`` (reaches exactly zero)."""
    speed = _norm3(velocity)
    if speed <= decel * dt:
        return np.zeros(3)
    return velocity * (1.0 - decel * dt / speed)


class LimitedPose:
    """The commanded TCP pose and its velocity (linear [m/s], angular [rad/s], world frame)."""

    def __init__(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        v_max: float,
        a_max: float,
        w_max: float,
        alpha_max: float,
        dt: float,
    ):
        self.v_max, self.a_max, self.w_max, self.alpha_max, self.dt = (
            v_max,
            a_max,
            w_max,
            alpha_max,
            dt,
        )
        self.position = np.array(position, dtype=float)
        self.rotation = np.array(rotation, dtype=float)
        self.velocity = np.zeros(3)
        self.angular_velocity = np.zeros(3)

    def hold_at(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Stop at once at the given pose (e-stop)."""
        self.position = np.array(position, dtype=float)
        self.rotation = np.array(rotation, dtype=float)
        self.velocity = np.zeros(3)
        self.angular_velocity = np.zeros(3)

    def approach(
        self,
        goal_position: np.ndarray,
        goal_rotation: np.ndarray,
        goal_velocity: np.ndarray | None = None,
        goal_angular_velocity: np.ndarray | None = None,
    ) -> tuple[float, float]:
        """One tick towards the goal pose, moving at ``goal_velocity`` [m/s] /
        ``goal_angular_velocity`` [rad/s] (fed forward; None: at rest);
        then how far the pose is from it: [m], [rad]."""
        out = approach_step(
            self.position,
            self.rotation,
            self.velocity,
            self.angular_velocity,
            goal_position,
            goal_rotation,
            _ZERO3 if goal_velocity is None else goal_velocity,
            _ZERO3 if goal_angular_velocity is None else goal_angular_velocity,
            self.v_max,
            self.a_max,
            self.w_max,
            self.alpha_max,
            self.dt,
        )
        self.position, self.velocity, self.angular_velocity, self.rotation = (
            out[0],
            out[1],
            out[2],
            out[3:6],
        )
        distance, angle, _ = out[6].tolist()
        return distance, angle

    def brake(self, decel: float, angular_decel: float) -> None:
        """One tick of a smooth stop."""
        self.velocity = braking_velocity(self.velocity, decel, self.dt)
        self.angular_velocity = braking_velocity(self.angular_velocity, angular_decel, self.dt)
        self._integrate()

    def sync(self, achieved: AchievedPose) -> None:
        """Continue from the pose the robot actually reached (anti wind-up).

        When the IK could not make the commanded step, a commanded pose that carried on would
        run ahead and the robot would lunge for it once freed. The velocity is left alone: it is
        this pose's own motion towards the goal, which the IK scales (e.g. near a singularity);
        taking the achieved velocity instead would compound that scaling tick after tick, and
        feed the arm's own motion back as a command.
        """
        self.position = np.array(achieved.position, dtype=float)
        self.rotation = np.array(achieved.rotation, dtype=float)

    def _integrate(self) -> None:
        pose = integrate(
            self.position, self.rotation, self.velocity, self.angular_velocity, self.dt
        )
        self.position, self.rotation = pose[0], pose[1:4]
