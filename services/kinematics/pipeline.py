"""The kinematics service's logic: IMU samples in, arm increments out (paper eq. 1-4).

    band samples ──SampleClock──▶ sampling instants estimated from the arrival stamps
                 ──ImuPairer──▶ (Q_U, Q_F) measured at the forearm sample time
                 ──ArmAlignment──▶ F_b ⊗ Q_meas ⊗ M_b⁻¹, in Σ_S
                 ──ArmModel.wrist_position (eq. 1-2) + the shoulder's rise──▶ p_SW, Q_F
                 ──IncrementTracker (eq. 3-4)──▶ Δp_SW, ΔQ_F

The alignment comes from a calibration file (``teleop calibrate``: mount and heading of each band)
or, without one, from the reference pose held during the first ``calibration_s``
(ReferencePoseCalibration). Nothing is produced while a calibration window is open. A re-zero
(``request_rezero``) keeps producing with the old alignment during its window, then corrects the
headings. The first pose after each calibration or re-zero starts a new increment chain (zero
increment, ``first``), so a change of alignment never shows up as motion. Not thread-safe: the
caller serialises calls.
"""

from __future__ import annotations

import logging
import math
from collections import Counter

import numpy as np

from common.arm_model import ArmModel
from common.increments import ArmIncrementValue, IncrementTracker
from schemas.messages import Band
from services.kinematics.alignment import ArmAlignment
from services.kinematics.calibration import (
    MAX_STILL_SPREAD_DEG,
    CalibrationResult,
    ReferencePoseCalibration,
)
from services.kinematics.pairing import DEFAULT_PAIR_WAIT_S, ImuPair, ImuPairer
from services.kinematics.rezero import RezeroResult, RezeroWindow
from services.kinematics.sample_clock import SampleClock
from services.kinematics.shoulder import shoulder_offset_m

log = logging.getLogger(__name__)


class KinematicsPipeline:
    def __init__(
        self,
        arm: ArmModel | None = None,
        calibration_s: float = 1.0,
        pair_wait_s: float = DEFAULT_PAIR_WAIT_S,
        max_gap_s: float = 0.1,
        alignment: ArmAlignment | None = None,
        rezero_s: float = 0.5,
        shoulder_rise_m_per_deg: float = 0.0,
    ):
        """``alignment``: from a calibration file; then no start-up calibration window.
        ``shoulder_rise_m_per_deg``: the shoulder model's rise (``shoulder``; 0: the paper's fixed
        shoulder)."""
        self.arm = arm or ArmModel()
        self.shoulder_rise_m_per_deg = shoulder_rise_m_per_deg
        # Each band's samples are stamped on arrival: their sampling instants are estimated.
        self.clocks = {Band.UPPER: SampleClock(), Band.FOREARM: SampleClock()}
        self._last_arrival: dict[Band, tuple[int, int]] = {}  # (stamp, seq) of each band's newest
        self.pairer = ImuPairer(max_wait_s=pair_wait_s, max_gap_s=max_gap_s)
        mounts = None if alignment is None else (alignment.upper.mount, alignment.forearm.mount)
        self.calibration = ReferencePoseCalibration(calibration_s, mounts=mounts)
        self.calibration.collecting = alignment is None
        self.alignment = alignment
        self.rezero = RezeroWindow(rezero_s)
        self.tracker = IncrementTracker()
        self.counts: Counter[str] = Counter()
        self.last_calibration: CalibrationResult | None = None
        self.last_rezero: RezeroResult | None = None

    def add_sample(
        self, band: Band, source_ts_ns: int, quaternion, seq: int | None = None
    ) -> list[ArmIncrementValue]:
        """Feed one IMU sample (``source_ts_ns``: its arrival stamp; ``seq``: its number in the
        band's stream, where the bus carries one); returns the increments it completes (usually
        0 or 1).

        A sample arrives after its predecessor in (stamp, seq) order: samples a driver hands over
        together share one arrival stamp and are told apart by their numbers; the same (stamp,
        seq) again is a duplicate, an older stamp stale (a replayed or reordered message).
        """
        q = np.asarray(quaternion, dtype=float)
        norm = math.sqrt(q @ q) if q.shape == (4,) else math.nan
        if not 0.5 < norm < 1.5:  # also NaN or inf in q
            self.counts["dropped_unusable"] += 1
            return []
        last = self._last_arrival.get(band)
        if seq is None:  # an in-process caller: no numbers and no duplicates, the stamp orders
            seq = 0 if last is None else last[1] + 1
        order = (source_ts_ns, seq)
        if last is not None and order <= last:
            self.counts[f"dropped_{'duplicate' if order == last else 'stale'}_{band.value}"] += 1
            return []
        self._last_arrival[band] = order
        q = q / norm
        add = self.pairer.add_upper if band is Band.UPPER else self.pairer.add_forearm
        pairs = add(self.clocks[band].retime(source_ts_ns), q)
        out: list[ArmIncrementValue] = []
        for pair in pairs:
            inc = self._process(pair)
            if inc is not None:
                out.append(inc)
        return out

    def restore_calibration(self, result: CalibrationResult) -> None:
        """Offsets of an earlier calibration: no calibration window; a new increment chain."""
        self.calibration.restore(result)
        self.last_calibration = result
        self.alignment = result.alignment
        self.tracker.reset()
        self.counts["calibrations_restored"] += 1

    def request_calibration(self) -> None:
        """The operator is in the reference pose: re-estimate the offsets from the next samples."""
        self.calibration.start()
        self.counts["calibration_requests"] += 1

    def request_rezero(self) -> bool:
        """The operator is in the reference pose: re-estimate the headings only (see ``rezero``).

        False (ignored) before the first calibration, or while a calibration is under way.
        """
        self.counts["rezero_requests"] += 1
        if self.alignment is None or self.calibration.collecting:
            self.counts["rezeros_ignored"] += 1
            log.warning("re-zero ignored: the bands are not calibrated yet")
            return False
        self.rezero.start()
        return True

    def _process(self, pair: ImuPair) -> ArmIncrementValue | None:
        if self.calibration.collecting:
            result = self.calibration.add(pair.source_ts_ns, pair.q_upper, pair.q_forearm)
            if result is None:
                return None
            self._on_calibrated(result)
        elif self.rezero.collecting and self.rezero.add(
            pair.source_ts_ns, pair.q_upper, pair.q_forearm
        ):
            self._on_rezero(self.rezero.estimate(self.alignment))
        q_u, q_f = self.alignment.correct(pair.q_upper, pair.q_forearm)
        p = self.arm.wrist_position(q_u, q_f)
        if self.shoulder_rise_m_per_deg:
            p = p + shoulder_offset_m(q_u, self.shoulder_rise_m_per_deg)
        if not np.isfinite(np.concatenate((p, q_f))).all():  # the chain keeps its last pose
            self.counts["dropped_nonfinite"] += 1
            return None
        inc = self.tracker.update(pair.source_ts_ns, p, q_f)
        if not inc.is_finite():  # cannot happen with finite inputs; guards the robot regardless
            self.counts["dropped_nonfinite"] += 1
            self.tracker.reset()
            return None
        self.counts["increments"] += 1
        return inc

    def _on_rezero(self, result: RezeroResult) -> None:
        self.last_rezero = result
        if not result.applied:
            self.counts["rezeros_refused"] += 1
            log.warning(
                "re-zero refused: %s; hold the arm straight forward and try again", result.refused
            )
            return
        self.alignment = self.alignment.with_heading_corrections(
            result.delta_upper_deg, result.delta_forearm_deg
        )
        # The alignment in use is what a restarted process must restore (node state file).
        self.last_calibration = CalibrationResult.from_alignment(
            self.alignment, result.samples, result.spread_deg
        )
        self.tracker.reset()
        self.counts["rezeros"] += 1
        self.counts["last_rezero_upper_mdeg"] = round(
            result.delta_upper_deg * 1000
        )  # for `teleop rezero`
        self.counts["last_rezero_forearm_mdeg"] = round(result.delta_forearm_deg * 1000)
        log.info(
            "re-zeroed from %d samples: heading drift upper "
            "%+.2f°, forearm %+.2f° removed (new increment chain)",
            result.samples,
            result.delta_upper_deg,
            result.delta_forearm_deg,
        )

    def _on_calibrated(self, result: CalibrationResult) -> None:
        self.last_calibration = result
        self.alignment = result.alignment
        self.rezero.collecting = False
        self.tracker.reset()
        self.counts["calibrations"] += 1
        yaw_u, yaw_f = result.yaw_deg
        log.info(
            "calibrated from %d samples: yaw offset upper %.1f°, forearm %.1f° (spread %.2f°)",
            result.samples,
            yaw_u,
            yaw_f,
            result.spread_deg,
        )
        if not result.still:
            log.warning(
                "calibration samples spread %.1f° (> %.1f°): "
                "was the operator still in the reference pose?",
                result.spread_deg,
                MAX_STILL_SPREAD_DEG,
            )

    def counters(self) -> dict[str, int]:
        out = dict(self.counts)
        out.update(self.pairer.counts)
        return out
