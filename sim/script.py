"""The virtual operator's script: where the wrist is, whether the hand squeezes, when to engage.

Times are seconds from the operator's start (``t``); positions metres in Σ_S (x forward, y left,
z up), the shoulder at the origin.

    0.0 - 4.5   hold the reference pose (arm straight forward); relax 0 - 2.5, squeeze 2.5 - 4.5
    4.5 - 6.0   minimum-jerk move to the shape's start pose (elbow bent, near START_BOX_M)
    6.0         Command ENGAGE (again at 6.5 and 7.0, in case a subscriber missed one)
    6.5 - ...   trace the path; squeeze during its middle third
    then        hold still (and keep streaming until stopped)

The emg service's demo calibration assumes rest 2.5 s then fist 2.0 s from the stream's start;
the kinematics calibrates from the first 1.0 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.arm_model import ArmModel
from sim.paths import WristPath, min_jerk

REST_END_S = 2.5
FIST_END_S = 4.5
MOVE_START_S = 4.5
MOVE_END_S = 6.0
ENGAGE_TIMES_S = (6.0, 6.5, 7.0)
PATH_START_S = 6.5
#: Bottom centre of the box the shape is drawn in [m] (elbow bent, comfortably inside the reach).
START_BOX_M = np.array([0.40, 0.0, -0.05])


@dataclass(frozen=True)
class OperatorScript:
    """The scripted wrist position [m] and grip intent as functions of time [s]."""

    arm: ArmModel
    path: WristPath
    start_offset_m: np.ndarray = field(
        default_factory=lambda: np.zeros(3)
    )  # path start from START_BOX_M

    @property
    def reference_m(self) -> np.ndarray:
        return self.arm.reference_wrist_position

    @property
    def start_m(self) -> np.ndarray:
        """Wrist position at engage, where the path begins [m]."""
        return START_BOX_M + self.start_offset_m

    @property
    def path_end_s(self) -> float:
        return PATH_START_S + self.path.duration_s

    def wrist_position(self, t_s) -> np.ndarray:
        """(n, 3) scripted wrist positions [m] at times ``t_s`` (no tremor)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        move = min_jerk((t - MOVE_START_S) / (MOVE_END_S - MOVE_START_S))[:, None]
        p = self.reference_m + move * (self.start_m - self.reference_m)
        on_path = t > PATH_START_S
        if np.any(on_path):
            p[on_path] += self.path.displacement(t[on_path] - PATH_START_S)
        return p

    def grip_intent(self, t_s) -> np.ndarray:
        """True where the operator means to squeeze (the hand closes)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        third = self.path.duration_s / 3
        calib = (t >= REST_END_S) & (t < FIST_END_S)
        during = (t >= PATH_START_S + third) & (t < PATH_START_S + 2 * third)
        return calib | during

    def check_reachable(self, samples: int = 2000) -> None:
        """Raise ValueError if the script ever takes the wrist out of the arm's reach."""
        t = np.linspace(0.0, self.path_end_s, samples)
        d = np.linalg.norm(self.wrist_position(t), axis=1)
        lo = abs(self.arm.upper_arm_m - self.arm.forearm_m)
        bad = (d > self.arm.reach_m + 1e-9) | (d < lo + 0.02)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(
                f"the wrist path leaves the arm's reach at t = {t[i]:.2f} s: shoulder-wrist "
                f"distance {d[i]:.3f} m, reachable {lo + 0.02:.3f}-{self.arm.reach_m:.3f} m"
            )
