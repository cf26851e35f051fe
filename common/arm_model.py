"""The operator's arm: two rigid segments from a fixed shoulder (paper Fig. 1, eq. 2).

Frames: the shoulder frame Σ_S is aligned with the robot base (precondition P1): x forward, y left,
z up. Each armband's +x axis lies along its segment, pointing distally (shoulder -> elbow for the
upper arm, elbow -> wrist for the forearm), so p_SE^E = [l_U, 0, 0] and p_EW^W = [l_F, 0, 0].

The calibration REFERENCE POSE (initial pose correction, P1) is what the operator holds at start:
both segments straight forward, band z up, i.e. Q_U = Q_F = identity and the wrist at
(l_U + l_F, 0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.quaternion import IDENTITY, rotation_matrix

#: Q_U and Q_F of the reference pose (w, x, y, z): both segments forward, band z up.
REFERENCE_QUATERNION = IDENTITY.copy()
REFERENCE_QUATERNION.flags.writeable = False

DEFAULT_UPPER_ARM_M = 0.30
DEFAULT_FOREARM_M = 0.25


@dataclass(frozen=True)
class ArmModel:
    """Segment lengths l_U, l_F [m] and the wrist position of eq. (2)."""

    upper_arm_m: float = DEFAULT_UPPER_ARM_M
    forearm_m: float = DEFAULT_FOREARM_M

    def __post_init__(self) -> None:
        for name in ("upper_arm_m", "forearm_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0.05 <= value <= 1.0):
                raise ValueError(f"{name} must be a length in [0.05, 1.0] m, got {value}")

    @property
    def reach_m(self) -> float:
        """Shoulder-to-wrist distance of the straight arm [m]."""
        return self.upper_arm_m + self.forearm_m

    def elbow_position(self, q_u) -> np.ndarray:
        """p_SE^S = R_E · [l_U, 0, 0] [m]."""
        return rotation_matrix(q_u)[:, 0] * self.upper_arm_m

    def wrist_position(self, q_u, q_f) -> np.ndarray:
        """Paper eq. (2): p_SW^S = R_E · [l_U, 0, 0] + R_W · [l_F, 0, 0] [m], in Σ_S.

        ``q_u``, ``q_f``: upper-arm and forearm quaternions (w, x, y, z) in Σ_S.
        """
        return self.elbow_position(q_u) + rotation_matrix(q_f)[:, 0] * self.forearm_m

    @property
    def reference_wrist_position(self) -> np.ndarray:
        """p_SW of the reference pose: (l_U + l_F, 0, 0) [m]."""
        return np.array([self.reach_m, 0.0, 0.0])
