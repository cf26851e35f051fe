"""The virtual operator's calibration poses (ingest ``--shape calibration``),
for ``teleop calibrate``.

Times are seconds from the operator's start; positions metres in Σ_S.

    0.0 - 4.0   the straight arm hangs still, the wrist 0.2° forward of straight below the shoulder
                (the slight lean gives the elbow-down rule of ``arm_ik`` a direction, so the arm
                is raised without twisting; a person's real pose errors are what
                ``teleop bench calibration`` varies)
    4.0 - 5.5   minimum-jerk raise of the wrist to the reference pose
    5.5 - 14.0  hold the reference pose (arm straight forward, band z up)
    14.0 - 15.5 minimum-jerk bend of the elbow, the upper arm staying forward, to the forearm
                pointing straight up (``teleop calibrate``'s check that the bands are not swapped)
    15.5 - ...  hold it until stopped (a long forward hold first: teleop calibrate captures it
                after 2 s of stillness, however late its samples reach it on a loaded host)

No squeeze. The virtual operator still sends its ENGAGE commands at 6, 6.5 and 7 s; nothing needs
them during a calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.paths import SampledPath, WristPath, min_jerk
from sim.script import OperatorScript

#: Forward lean of the hanging arm [deg].
HANG_FORWARD_DEG = 0.2
#: No shape is traced.
_NO_PATH = SampledPath(np.array([0.0, 1.0]), np.zeros((2, 3)))


@dataclass(frozen=True)
class CalibrationPoseScript(OperatorScript):
    """Hanging, then straight forward, instead of the shape script's phases."""

    path: WristPath = field(default=_NO_PATH)
    hang_s: float = 4.0
    raise_s: float = 1.5
    bend_at_s: float = 14.0

    @property
    def hang_m(self) -> np.ndarray:
        lean = np.radians(HANG_FORWARD_DEG)
        return self.arm.reach_m * np.array([np.sin(lean), 0.0, -np.cos(lean)])

    def wrist_position(self, t_s) -> np.ndarray:
        """(n, 3) wrist positions [m] at times ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        s = min_jerk((t - self.hang_s) / self.raise_s)[:, None]
        p = self.hang_m + s * (self.arm.reference_wrist_position - self.hang_m)
        bend = min_jerk((t - self.bend_at_s) / self.raise_s)[:, None]
        forearm_up = np.array([self.arm.upper_arm_m, 0.0, self.arm.forearm_m])
        return p + bend * (forearm_up - self.arm.reference_wrist_position)

    def grip_intent(self, t_s) -> np.ndarray:
        return np.zeros(len(np.atleast_1d(t_s)), dtype=bool)
