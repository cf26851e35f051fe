"""A TCP pose that moves towards a goal with bounded speed and acceleration.

The commanded pose of the robot moves towards its goal: each tick its linear and angular
velocity change by at most ``accel × dt`` and stay below the speed limits, and they follow the
braking profile of the discrete motion (about √(2·a·d)), so the pose arrives at a goal of
distance d without overshoot. A target that jumps therefore produces a smooth motion, never a
jump of the robot. The pose is only ever set to where the robot already is (anti wind-up,
e-stop).
Positions in Σ_MB [m], rotations as 3×3 matrices, angular quantities as world-frame rotation
vectors [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(slots=True)
class AchievedPose:
    """The TCP pose (Σ_MB) the IK's joint command reached in the last tick, and whether the IK
    had to cut its step short (joint limit, step caps, singularity)."""

    position: np.ndarray  # [m]
    rotation: np.ndarray  # 3×3
    limited: bool = False


def _norm3(v: np.ndarray) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def stopping_speed(distance: float, a_max: float, dt: float) -> float:
    """Largest speed from which ticks of decelerating by a_max·dt stop within ``distance``.

    Stopping from n·a·dt covers a·dt²·n(n+1)/2 (position integrated with the new velocity), so
    n = (√(1 + 8d / (a·dt²)) − 1) / 2; for d ≫ a·dt² this is √(2·a·d) − a·dt/2.
    """
    step = a_max * dt
    return step * (math.sqrt(1.0 + 8.0 * distance / (step * dt)) - 1.0) / 2.0


def approach_velocity(error: np.ndarray, velocity: np.ndarray, v_max: float, a_max: float,
                      dt: float) -> np.ndarray:
    """Next velocity towards a goal ``error`` away, from ``velocity``, within v_max and a_max.

    The desired speed is the largest that can still stop at the goal, reach it this tick
    (d / dt) and respect v_max; the change from the current velocity is clipped to a_max·dt.
    """
    ex, ey, ez = error.tolist()  # plain floats: much cheaper than numpy for 3 values
    vx, vy, vz = velocity.tolist()
    distance = math.hypot(ex, ey, ez)
    gain = 0.0  # desired velocity = gain · error
    if distance > 1e-12:
        gain = min(v_max, stopping_speed(distance, a_max, dt), distance / dt) / distance
    cx, cy, cz = gain * ex - vx, gain * ey - vy, gain * ez - vz
    change = math.hypot(cx, cy, cz)
    if change > a_max * dt:
        shrink = a_max * dt / change
        cx, cy, cz = cx * shrink, cy * shrink, cz * shrink
    return np.array([vx + cx, vy + cy, vz + cz])


def braking_velocity(velocity: np.ndarray, decel: float, dt: float) -> np.ndarray:
    """Velocity after one tick of braking at ``decel`` (reaches exactly zero)."""
    speed = _norm3(velocity)
    if speed <= decel * dt:
        return np.zeros(3)
    return velocity * (1.0 - decel * dt / speed)


class LimitedPose:
    """The commanded TCP pose and its velocity (linear [m/s], angular [rad/s], world frame)."""

    def __init__(self, position: np.ndarray, rotation: np.ndarray, v_max: float, a_max: float,
                 w_max: float, alpha_max: float, dt: float):
        self.v_max, self.a_max, self.w_max, self.alpha_max, self.dt = v_max, a_max, w_max, alpha_max, dt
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

    def approach(self, goal_position: np.ndarray, goal_rotation: np.ndarray) -> None:
        """One tick towards the goal pose."""
        self.velocity = approach_velocity(
            goal_position - self.position, self.velocity, self.v_max, self.a_max, self.dt
        )
        rotation_error = pin.log3(goal_rotation @ self.rotation.T)
        self.angular_velocity = approach_velocity(
            rotation_error, self.angular_velocity, self.w_max, self.alpha_max, self.dt
        )
        self._integrate()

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
        self.position = self.position + self.velocity * self.dt
        if self.angular_velocity.any():
            self.rotation = pin.exp3(self.angular_velocity * self.dt) @ self.rotation
