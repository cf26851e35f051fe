"""How the operator's forearm rotation turns the TCP:
``orientation_mode`` and ``orientation_scale``.

The sync's target orientation is Q_R = ΔQ·Q_R0 (eq. 16-17): the forearm's rotation since engaging,
ΔQ, in the base frame Σ_MB, applied to the TCP's orientation at engage Q_R0. The robot takes the
target's orientation when it starts following, R_0, as that reference and maps each target's
rotation since then, R_Δ = R·R_0ᵀ:

- ``full``: R_Δ itself, its angle times the scale (scale 1: the target unchanged);
- ``yaw``: R_Δ's twist about the base z axis only (heading), its angle times the scale: tilting
  the forearm no longer tilts the gripper, which keeps the arm out of the wrist's limits and
  singularities in large motions;
- ``none``: no rotation: the TCP keeps the orientation it engaged with (position only).

Rotation matrices are 3×3 in Σ_MB.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

MODES = ("full", "yaw", "none")


def yaw_of(rotation: np.ndarray) -> float:
    """Angle [rad] of the rotation's twist about z (swing-twist decomposition):
    2·atan2(q_z, q_w)."""
    R = rotation
    return 2.0 * math.atan2(R[1, 0] - R[0, 1], 1.0 + R[0, 0] + R[1, 1] + R[2, 2])


def rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class OrientationMapping:
    """Maps target orientations relative to the one the robot engaged with (see the module)."""

    def __init__(self, mode: str = "full", scale: float = 1.0):
        if mode not in MODES:
            raise ValueError(f"unknown orientation mode {mode!r}: choose one of {', '.join(MODES)}")
        self.mode, self.scale = mode, scale
        self.identity = mode == "full" and scale == 1.0  # the target passes unchanged
        self._reference: np.ndarray | None = None

    def release(self) -> None:
        """The robot stopped following: the next :meth:`apply` latches a new reference."""
        self._reference = None

    def apply(self, rotation: np.ndarray) -> np.ndarray:
        """The commanded orientation for the target orientation ``rotation``."""
        if self.identity:
            return rotation
        if self._reference is None:
            self._reference = np.array(rotation, dtype=float)
        reference = self._reference
        if self.mode == "none":
            return reference
        delta = rotation @ reference.T
        if self.mode == "yaw":
            return rotation_z(self.scale * yaw_of(delta)) @ reference
        return pin.exp3(self.scale * pin.log3(delta)) @ reference
