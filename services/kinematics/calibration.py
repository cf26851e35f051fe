"""Band calibration (preconditions P1 and P2): from
poses the operator holds to each band's alignment.

Model and correction (``services.kinematics.alignment``): Q_meas = H_b ⊗ Q_b ⊗ M_b, corrected
Q_b = F_b ⊗ Q_meas ⊗ M_b⁻¹, with F_b the inverse of the band's inertial-frame heading and M_b how
the band sits on its limb.

One pose: the reference pose (kinematics start-up, and the CALIBRATE command)
    While the operator holds the reference pose (Q_b = R_ref: both segments forward, band z up)
    we average the measured quaternions with scipy's ``Rotation.mean`` (Markley's eigenvector
    average) and take

        F_b = R_ref ⊗ M_b ⊗ mean_b⁻¹

    with the mount M_b from a two-pose calibration if there is one, else identity. Exact in the
    reference pose whatever the offset's axis. With an unknown mount (M_b ≠ identity, taken as
    identity) every other pose is seen with its rotation axes turned by the mount,
    F_b ⊗ Q_meas = M_b ⊗ Q_b ⊗ M_b⁻¹: a band turned 30° about the forearm makes a pure elbow
    flexion look partly sideways (``teleop bench calibration`` measures it).

Two poses: the arm hanging, then straight forward (``teleop calibrate``, :func:`estimate_two_pose`)
    Hanging still, each straight segment points down along gravity, so the up direction seen in
    the band's frame is minus the limb axis, whatever the band's heading and however the arm is
    turned about the vertical: x_b = −R_hang⁻¹ z. Forward and level, the up direction in the band's
    frame is the limb's z: z_b = R_fwd⁻¹ z. These fix the mount: M_b⁻¹ maps x to x_b exactly and
    z to z_b as nearly as orthogonality allows (``Rotation.align_vectors``, the first pair weighted
    infinitely; a forward arm held a little up or down tilts z_b towards x_b, which the projection
    removes, so elevation does not corrupt the roll). The limb's direction in Σ_I in the forward
    pose, R_fwd x_b, has the heading ψ_b; F_b = Rz(−ψ_b).

    What is observable: the hanging pose carries no heading (its axis is vertical); the forward
    pose defines "forward" (Σ_S x is where the arm points: pointing 2° off is a 2° heading error)
    and the band's roll ("z up" in that pose, so a twisted forearm is a roll error). Checks: each
    pose held still (spread ≤ ``MAX_STILL_SPREAD_DEG``), the forward arm level within
    ``MAX_ELEVATION_DEG``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from common.arm_model import REFERENCE_QUATERNION
from common.quaternion import IDENTITY, from_rotation, to_rotation
from services.kinematics.alignment import (
    X_AXIS,
    Z_AXIS,
    ArmAlignment,
    BandAlignment,
    elevation_deg,
    heading_deg,
    yaw_quaternion,
)

#: Spread of the calibration samples above which the operator evidently moved [deg].
MAX_STILL_SPREAD_DEG = 5.0
#: Largest elevation of the arm held "straight forward" (above or below horizontal) [deg].
MAX_ELEVATION_DEG = 20.0


def mean_and_spread(quaternions) -> tuple[Rotation, float]:
    """Markley mean of (n, 4) quaternions and the largest angle of one from it [deg]."""
    measured = to_rotation(np.asarray(quaternions, dtype=float))
    mean = measured.mean()
    return mean, float(np.degrees(np.max((mean.inv() * measured).magnitude())))


class PoseWindow:
    """Paired band samples over ``duration_s`` of source time, while the operator holds a pose.

    The pair that closes the window (the first at or after ``duration_s``) is not collected.
    """

    def __init__(self, duration_s: float):
        if not duration_s > 0:
            raise ValueError(f"calibration duration must be positive, got {duration_s}")
        self.duration_ns = int(duration_s * 1e9)
        self.upper: list[np.ndarray] = []
        self.forearm: list[np.ndarray] = []
        self._start_ns: int | None = None

    def clear(self) -> None:
        self.upper.clear()
        self.forearm.clear()
        self._start_ns = None

    def add(self, ts_ns: int, q_upper, q_forearm) -> bool:
        """Collect one pair; True once the window is complete (this pair not collected)."""
        if self._start_ns is None:
            self._start_ns = ts_ns
        if ts_ns - self._start_ns < self.duration_ns:
            self.upper.append(np.asarray(q_upper, dtype=float))
            self.forearm.append(np.asarray(q_forearm, dtype=float))
            return False
        return True

    def __len__(self) -> int:
        return len(self.upper)


@dataclass(frozen=True)
class CalibrationResult:
    """What one reference-pose calibration found: offsets and how still the operator was."""

    samples: int
    offset_upper: Rotation  # F_U
    offset_forearm: Rotation  # F_F
    spread_deg: float  # largest angle of a sample from its band's mean
    mount_upper: np.ndarray = field(default_factory=lambda: IDENTITY.copy())  # M_U used
    mount_forearm: np.ndarray = field(default_factory=lambda: IDENTITY.copy())  # M_F used

    @property
    def yaw_deg(self) -> tuple[float, float]:
        """Heading part of F_U and F_F [deg] (Z-Y-X Euler yaw), for logs."""
        return tuple(
            float(r.as_euler("ZYX", degrees=True)[0])
            for r in (self.offset_upper, self.offset_forearm)
        )

    @property
    def still(self) -> bool:
        return self.spread_deg <= MAX_STILL_SPREAD_DEG

    @property
    def alignment(self) -> ArmAlignment:
        return ArmAlignment(
            BandAlignment(from_rotation(self.offset_upper), self.mount_upper),
            BandAlignment(from_rotation(self.offset_forearm), self.mount_forearm),
        )

    @classmethod
    def from_alignment(
        cls, alignment: ArmAlignment, samples: int, spread_deg: float
    ) -> CalibrationResult:
        """The alignment in use (e.g. after a re-zero) as a result,
        so it can be saved and restored."""
        return cls(
            samples,
            to_rotation(alignment.upper.frame),
            to_rotation(alignment.forearm.frame),
            spread_deg,
            alignment.upper.mount,
            alignment.forearm.mount,
        )

    def to_json(self) -> dict:
        return {
            "samples": self.samples,
            "spread_deg": self.spread_deg,
            "offset_upper": from_rotation(self.offset_upper).tolist(),
            "offset_forearm": from_rotation(self.offset_forearm).tolist(),
            "mount_upper": np.asarray(self.mount_upper).tolist(),
            "mount_forearm": np.asarray(self.mount_forearm).tolist(),
        }

    @classmethod
    def from_json(cls, data: dict) -> CalibrationResult:
        """Inverse of :meth:`to_json`; KeyError, TypeError or ValueError for anything else."""
        alignment = ArmAlignment(
            BandAlignment(data["offset_upper"], data.get("mount_upper", IDENTITY)),
            BandAlignment(data["offset_forearm"], data.get("mount_forearm", IDENTITY)),
        )
        return cls.from_alignment(alignment, int(data["samples"]), float(data["spread_deg"]))


class ReferencePoseCalibration:
    """Collects ``duration_s`` of paired samples in the reference pose, then estimates F_b.

    ``mounts``: the bands' M_b (from a two-pose calibration), kept; default identity. Until the
    first calibration completes :meth:`correct` is unavailable (:attr:`calibrated` False).
    """

    def __init__(
        self,
        duration_s: float = 1.0,
        reference_q=REFERENCE_QUATERNION,
        mounts: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        self._window = PoseWindow(duration_s)
        self.duration_ns = self._window.duration_ns
        self._reference = to_rotation(reference_q)
        self.mounts = mounts or (IDENTITY.copy(), IDENTITY.copy())
        self.collecting = True
        self.result: CalibrationResult | None = None

    @property
    def calibrated(self) -> bool:
        return self.result is not None

    def start(self) -> None:
        """Begin a new window with the next sample (the operator is in the reference pose)."""
        self._window.clear()
        self.collecting = True

    def restore(self, result: CalibrationResult) -> None:
        """Use an earlier result (its mounts too); no calibration window."""
        self.result = result
        self.mounts = (result.mount_upper, result.mount_forearm)
        self.collecting = False

    def add(self, ts_ns: int, q_upper, q_forearm) -> CalibrationResult | None:
        """Collect one pair; returns the result once the window is complete."""
        if not self._window.add(ts_ns, q_upper, q_forearm):
            return None
        self.result = self._estimate()
        self.collecting = False
        return self.result

    def _estimate(self) -> CalibrationResult:
        offsets, spread = [], 0.0
        for quats, mount in zip((self._window.upper, self._window.forearm), self.mounts):
            mean, band_spread = mean_and_spread(quats)
            offsets.append(self._reference * to_rotation(mount) * mean.inv())
            spread = max(spread, band_spread)
        return CalibrationResult(len(self._window), offsets[0], offsets[1], spread, *self.mounts)

    def correct(self, q_upper, q_forearm) -> tuple[np.ndarray, np.ndarray]:
        """Q_b = F_b ⊗ Q_meas ⊗ M_b⁻¹ for both bands, (w, x, y, z) in Σ_S."""
        if self.result is None:
            raise RuntimeError("not calibrated yet")
        return self.result.alignment.correct(q_upper, q_forearm)


# -- two poses: hanging, then forward --------------------------------------------------------------
@dataclass(frozen=True)
class TwoPoseBand:
    """One band's two-pose estimate and how well the poses were held."""

    alignment: BandAlignment
    hang_spread_deg: float
    forward_spread_deg: float
    forward_elevation_deg: float  # of the limb in the forward pose, from the hanging pose's axis

    def problems(self, band: str) -> list[str]:
        out = []
        for pose, spread in (
            ("hanging", self.hang_spread_deg),
            ("forward", self.forward_spread_deg),
        ):
            if spread > MAX_STILL_SPREAD_DEG:
                out.append(
                    f"{band} band moved during the {pose} pose "
                    f"({spread:.1f}° > {MAX_STILL_SPREAD_DEG:g}°)"
                )
        if abs(self.forward_elevation_deg) > MAX_ELEVATION_DEG:
            out.append(
                f"{band} segment was {self.forward_elevation_deg:+.0f}° from "
                f"horizontal in the forward pose (more than {MAX_ELEVATION_DEG:g}°): "
                "was the arm straight forward, and hanging before?"
            )
        return out


@dataclass(frozen=True)
class TwoPoseResult:
    upper: TwoPoseBand
    forearm: TwoPoseBand

    @property
    def alignment(self) -> ArmAlignment:
        return ArmAlignment(self.upper.alignment, self.forearm.alignment)

    def problems(self) -> list[str]:
        """Why the poses were not as asked; empty if the calibration is usable."""
        return self.upper.problems("upper-arm") + self.forearm.problems("forearm")


def estimate_band(hang_q, forward_q) -> TwoPoseBand:
    """One band's mount and heading offset from its (n, 4) hanging and (m, 4) forward samples."""
    hang, hang_spread = mean_and_spread(hang_q)
    forward, forward_spread = mean_and_spread(forward_q)
    limb_axis = -hang.inv().apply(
        Z_AXIS
    )  # the limb's x in band coordinates: it hangs along gravity
    limb_up = forward.inv().apply(Z_AXIS)  # the limb's z in band coordinates, forward and level
    # align_vectors(a, b) finds R with a ≈ R b: here R maps limb coordinates to band ones, = M⁻¹.
    mount_inv, _ = Rotation.align_vectors(
        [limb_axis, limb_up], [X_AXIS, Z_AXIS], weights=[np.inf, 1.0]
    )
    direction = forward.apply(limb_axis)  # the limb's axis in Σ_I, forward pose
    alignment = BandAlignment(
        yaw_quaternion(-heading_deg(direction)), from_rotation(mount_inv.inv())
    )
    return TwoPoseBand(alignment, hang_spread, forward_spread, elevation_deg(direction))


def estimate_two_pose(hang_upper, hang_forearm, forward_upper, forward_forearm) -> TwoPoseResult:
    """Both bands' alignments from the hanging and forward windows
    (each (n, 4) measured quaternions)."""
    return TwoPoseResult(
        estimate_band(hang_upper, forward_upper), estimate_band(hang_forearm, forward_forearm)
    )
