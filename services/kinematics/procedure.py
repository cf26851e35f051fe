"""The guided two-pose calibration (``teleop calibrate``): capture each pose from the live stream.

The person is prompted for a pose; the pose is captured as soon as it has been held still for
``hold_s`` (every sample of the last ``hold_s`` within ``max_spread_deg`` of their mean, both
bands). The forward pose counts only once the arm has left the hanging pose: each band's up
direction (in its own frame) has turned by at least ``MIN_POSE_CHANGE_DEG`` from the hanging
pose's. Nothing here waits or prints: the caller feeds paired samples, reads :attr:`step` and
shows :data:`PROMPTS`. The estimate itself is ``calibration.estimate_two_pose``.
"""

from __future__ import annotations

from collections import deque
from enum import Enum

import numpy as np

from services.kinematics.alignment import Z_AXIS
from services.kinematics.calibration import TwoPoseResult, estimate_two_pose, mean_and_spread

#: Angle the band's up direction must turn between the hanging and the forward pose [deg]
#: (90 if done right).
MIN_POSE_CHANGE_DEG = 60.0
#: Stillness is checked every this many samples (a Markley mean of a few seconds costs ~0.1 ms).
CHECK_EVERY = 5


class Step(str, Enum):
    HANG = "hang"
    FORWARD = "forward"
    DONE = "done"


PROMPTS = {
    Step.HANG: "Let the arm hang still at your side, straight and relaxed.",
    Step.FORWARD: (
        "Raise the straight arm forward to shoulder height, palm down, and hold it still."
    ),
}


class GuidedCalibration:
    """Hanging pose, then forward pose, from paired (upper, forearm) measured quaternions."""

    def __init__(self, hold_s: float = 2.0, max_spread_deg: float = 3.0):
        if not hold_s > 0 or not max_spread_deg > 0:
            raise ValueError("hold_s and max_spread_deg must be positive")
        self.hold_ns = int(hold_s * 1e9)
        self.max_spread_deg = max_spread_deg
        self.step = Step.HANG
        self._window: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        self._since_check = 0
        self._hang: tuple[np.ndarray, np.ndarray] | None = None
        self._hang_up: tuple[np.ndarray, np.ndarray] | None = (
            None  # up direction in each band's frame
        )
        self.result: TwoPoseResult | None = None
        self.last_spread_deg = float("nan")  # of the newest full window, for progress displays

    def add(self, ts_ns: int, q_upper, q_forearm) -> Step | None:
        """Feed one pair; returns the new step when a pose has just been captured."""
        if self.step is Step.DONE:
            return None
        self._window.append(
            (ts_ns, np.asarray(q_upper, dtype=float), np.asarray(q_forearm, dtype=float))
        )
        while ts_ns - self._window[0][0] > self.hold_ns:
            self._window.popleft()
        self._since_check += 1
        if ts_ns - self._window[0][0] < self.hold_ns * 0.98 or self._since_check < CHECK_EVERY:
            return None
        self._since_check = 0
        upper = np.array([u for _, u, _ in self._window])
        forearm = np.array([f for _, _, f in self._window])
        (mean_u, spread_u), (mean_f, spread_f) = mean_and_spread(upper), mean_and_spread(forearm)
        self.last_spread_deg = max(spread_u, spread_f)
        if self.last_spread_deg > self.max_spread_deg:
            return None
        up = (mean_u.inv().apply(Z_AXIS), mean_f.inv().apply(Z_AXIS))
        if self.step is Step.HANG:
            self._hang, self._hang_up = (upper, forearm), up
            self.step = Step.FORWARD
        else:
            turned = [
                np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0)))
                for a, b in zip(up, self._hang_up)
            ]
            if min(turned) < MIN_POSE_CHANGE_DEG:
                return None  # still (or again) hanging
            self.result = estimate_two_pose(self._hang[0], self._hang[1], upper, forearm)
            self.step = Step.DONE
        self._window.clear()
        return self.step
