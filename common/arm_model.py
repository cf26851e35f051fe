"""The operator's arm: two rigid segments from a fixed shoulder (paper Fig. 1, eq. 2).

Frames: the shoulder frame Σ_S is aligned with the robot base (precondition P1): x forward, y left,
z up. Each armband's +x axis lies along its segment, pointing distally (shoulder -> elbow for the
upper arm, elbow -> wrist for the forearm), so p_SE^E = [l_U, 0, 0] and p_EW^W = [l_F, 0, 0].

The calibration REFERENCE POSE (initial pose correction, P1) is what the operator holds at start:
both segments straight forward, band z up, i.e. Q_U = Q_F = identity and the wrist at
(l_U + l_F, 0, 0).

The same frames serve the LEFT arm (``ArmSide``; docs/calibration.md, "The left arm"): x still
runs along the segment distally and z is up in the reference pose (palm down), so y = z × x points
left on both arms (medially on the right arm, laterally on the left). Each limb frame is a proper
rotation, eq. (2) and the reference pose are the same on both arms, and a left arm that is the
mirror image (y -> -y) of a right arm has the mirrored p_SW. What the side changes lies elsewhere:
the forearm band's EMG channel order relative to the muscles (``services.emg.laterality``) and,
in the world, the body itself (``sim.laterality``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from common.quaternion import IDENTITY, rotation_matrix

#: Q_U and Q_F of the reference pose (w, x, y, z): both segments forward, band z up.
REFERENCE_QUATERNION = IDENTITY.copy()
REFERENCE_QUATERNION.flags.writeable = False

#: The arm the bands are worn on.
ArmSide = Literal["right", "left"]
ARM_SIDES: tuple[str, ...] = ("right", "left")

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
