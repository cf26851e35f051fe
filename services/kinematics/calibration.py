"""Initial pose correction (precondition P1): align each band's inertial frame Σ_I with Σ_S.

A band reports its orientation w.r.t. its own inertial frame, which differs from the shoulder
frame by an unknown rotation (mostly yaw: gravity fixes pitch and roll, nothing fixes heading):
Q_meas = O_b ⊗ Q_b. While the operator holds the reference pose (Q_b = R_ref, both segments
forward, band z up) we average the measured quaternions with scipy's ``Rotation.mean`` (Markley's
eigenvector average) and take

    C_b = R_ref ⊗ mean_b^-1,    corrected Q_b = C_b ⊗ Q_meas,

which recovers O_b^-1 whatever the offset's axis. Applied on the left, so it is a change of frame
and not a change of the band's mounting on the limb.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from common.arm_model import REFERENCE_QUATERNION
from common.quaternion import from_rotation, multiply, to_rotation

#: Spread of the calibration samples above which the operator evidently moved [deg].
MAX_STILL_SPREAD_DEG = 5.0


@dataclass(frozen=True)
class CalibrationResult:
    """What one calibration found: offsets and how still the operator was."""

    samples: int
    offset_upper: Rotation  # C_U
    offset_forearm: Rotation  # C_F
    spread_deg: float  # largest angle of a sample from its band's mean

    @property
    def yaw_deg(self) -> tuple[float, float]:
        """Heading part of C_U and C_F [deg] (Z-Y-X Euler yaw), for logs."""
        return tuple(float(r.as_euler("ZYX", degrees=True)[0]) for r in (self.offset_upper, self.offset_forearm))

    @property
    def still(self) -> bool:
        return self.spread_deg <= MAX_STILL_SPREAD_DEG


class ReferencePoseCalibration:
    """Collects ``duration_s`` of paired samples in the reference pose, then corrects every sample.

    Until the first calibration completes :meth:`correct` is unavailable (:attr:`calibrated` False).
    """

    def __init__(self, duration_s: float = 1.0, reference_q=REFERENCE_QUATERNION):
        if not duration_s > 0:
            raise ValueError(f"calibration duration must be positive, got {duration_s}")
        self.duration_ns = int(duration_s * 1e9)
        self._reference = to_rotation(reference_q)
        self._upper: list[np.ndarray] = []
        self._forearm: list[np.ndarray] = []
        self._start_ns: int | None = None
        self.collecting = True
        self.result: CalibrationResult | None = None

    @property
    def calibrated(self) -> bool:
        return self.result is not None

    def start(self) -> None:
        """Begin a new window with the next sample (the operator is in the reference pose)."""
        self._upper.clear()
        self._forearm.clear()
        self._start_ns = None
        self.collecting = True

    def add(self, ts_ns: int, q_upper, q_forearm) -> CalibrationResult | None:
        """Collect one pair; returns the result once the window is complete.

        The pair that closes the window (the first at or after ``duration_s``) is not collected:
        it is the first pose measured with the new offsets.
        """
        if self._start_ns is None:
            self._start_ns = ts_ns
        if ts_ns - self._start_ns < self.duration_ns:
            self._upper.append(np.asarray(q_upper, dtype=float))
            self._forearm.append(np.asarray(q_forearm, dtype=float))
            return None
        self.result = self._estimate()
        self._c_upper = from_rotation(self.result.offset_upper)
        self._c_forearm = from_rotation(self.result.offset_forearm)
        self.collecting = False
        return self.result

    def _estimate(self) -> CalibrationResult:
        offsets, spread = [], 0.0
        for quats in (self._upper, self._forearm):
            measured = to_rotation(np.array(quats))
            mean = measured.mean()
            offsets.append(self._reference * mean.inv())
            spread = max(spread, float(np.max((mean.inv() * measured).magnitude())))
        return CalibrationResult(len(self._upper), offsets[0], offsets[1], float(np.degrees(spread)))

    def correct(self, q_upper, q_forearm) -> tuple[np.ndarray, np.ndarray]:
        """Q_b = C_b ⊗ Q_meas for both bands, (w, x, y, z) in Σ_S."""
        if self.result is None:
            raise RuntimeError("not calibrated yet")
        # numpy Hamilton product: per sample, scipy Rotation objects cost ~50 µs each.
        return multiply(self._c_upper, q_upper), multiply(self._c_forearm, q_forearm)
