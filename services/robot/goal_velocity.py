"""The goal's own velocity, estimated from the targets as they arrive,
for the governor's feedforward.

Targets come at about 1 kHz but not one per tick (two in one, none in the next), so the velocity
is taken between successive distinct goals over their arrival times, then low-passed (first order,
``goal_velocity_time_constant_s``). A gap longer than ``GAP_S`` restarts it from rest: a held or
resumed stream is not a moving goal. Linear [m/s] and angular [rad/s, world-frame rotation
vector] in Σ_MB.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

GAP_S = 0.05


class GoalVelocity:
    """Low-passed finite-difference velocity of the goal pose."""

    def __init__(self, time_constant_s: float):
        self.time_constant_s = time_constant_s
        self.linear = np.zeros(3)
        self.angular = np.zeros(3)
        self._last: tuple[np.ndarray, np.ndarray, float] | None = None

    def reset(self) -> None:
        self.linear, self.angular, self._last = np.zeros(3), np.zeros(3), None

    def update(self, position: np.ndarray, rotation: np.ndarray, received_s: float) -> None:
        """A goal (position [m], rotation 3×3) that arrived at ``received_s`` [s]; the same goal
        again (same arrival time) changes nothing."""
        last = self._last
        if last is not None and received_s == last[2]:
            return
        self._last = (position, rotation, received_s)
        if last is None:
            return
        dt = received_s - last[2]
        if dt <= 0.0 or dt > GAP_S:
            self.linear, self.angular = np.zeros(3), np.zeros(3)
            return
        alpha = 1.0 - math.exp(-dt / self.time_constant_s) if self.time_constant_s > 0 else 1.0
        self.linear += alpha * ((position - last[0]) / dt - self.linear)
        self.angular += alpha * (pin.log3(rotation @ last[1].T) / dt - self.angular)
