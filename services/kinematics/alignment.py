"""How each band's measurement relates to its limb in Σ_S, and the correction back (P1 and P2).

Measurement model of a band b on its limb (upper arm or forearm)::

    Q_meas = H_b ⊗ Q_b ⊗ M_b

- Q_b: the limb's orientation in Σ_S, in the frame of ``common.arm_model`` (x along the segment,
  distally; z up in the reference pose). Eq. (2) needs this.
- H_b: the band's inertial frame Σ_I w.r.t. Σ_S: a heading (yaw about the vertical) that nobody
  knows and that drifts, Rz(ψ_b) in the virtual operator's sensor model. ψ_b, the *heading
  offset*, is the heading the band reports for a limb pointing straight forward (along Σ_S x).
- M_b: how the band sits on the limb (its *mount*): mostly a rotation about the limb axis (where
  on the arm's circumference the band's logo is), plus a small tilt; also a flip if the band is
  worn the other way round (its x pointing proximally).

The correction is ``Q_b = F_b ⊗ Q_meas ⊗ M_b⁻¹`` with F_b = H_b⁻¹: a change of frame on the left
and of body axes on the right. A calibration from one pose alone cannot separate the two; it puts
everything into F_b, which is exact in that pose but rotates the axes of every other motion by the
mount (see ``calibration``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.quaternion import IDENTITY, conjugate, multiply, rotation_matrix
from schemas.messages import Band

X_AXIS = np.array([1.0, 0.0, 0.0])
Z_AXIS = np.array([0.0, 0.0, 1.0])


def heading_deg(direction) -> float:
    """Heading (yaw from x towards y) of a direction's horizontal part [deg]."""
    return float(np.degrees(np.arctan2(direction[1], direction[0])))


def elevation_deg(direction) -> float:
    """Angle of a direction above the horizontal [deg]."""
    d = np.asarray(direction, dtype=float)
    return float(np.degrees(np.arcsin(np.clip(d[2] / np.linalg.norm(d), -1.0, 1.0))))


def yaw_quaternion(deg: float) -> np.ndarray:
    """Rz(deg) as (w, x, y, z)."""
    half = np.radians(deg) / 2
    return np.array([np.cos(half), 0.0, 0.0, np.sin(half)])


@dataclass(frozen=True)
class BandAlignment:
    """F_b and M_b of one band; :meth:`correct` gives the limb orientation Q_b in Σ_S."""

    frame: np.ndarray = field(default_factory=lambda: IDENTITY.copy())  # F_b (w, x, y, z)
    mount: np.ndarray = field(default_factory=lambda: IDENTITY.copy())  # M_b (w, x, y, z)

    def __post_init__(self) -> None:
        for name in ("frame", "mount"):
            q = np.asarray(getattr(self, name), dtype=float)
            if q.shape != (4,) or not np.all(np.isfinite(q)) or not 0.9 < np.linalg.norm(q) < 1.1:
                raise ValueError(f"{name} must be a unit quaternion (w, x, y, z), got {q}")
            object.__setattr__(self, name, q / np.linalg.norm(q))
        object.__setattr__(self, "_mount_inv", conjugate(self.mount))

    def correct(self, q_meas) -> np.ndarray:
        """Q_b = F_b ⊗ Q_meas ⊗ M_b⁻¹ (w, x, y, z); numpy products, as this runs per sample."""
        return multiply(multiply(self.frame, q_meas), self._mount_inv)

    def limb_direction(self, q_meas) -> np.ndarray:
        """The limb's axis (its x) in Σ_S for a measurement."""
        return rotation_matrix(self.correct(q_meas))[:, 0]

    def with_heading_correction(self, delta_deg: float) -> BandAlignment:
        """The alignment after turning Σ_S's estimate by -delta about the vertical (re-zero)."""
        return BandAlignment(multiply(yaw_quaternion(-delta_deg), self.frame), self.mount)

    @property
    def heading_offset_deg(self) -> float:
        """ψ_b: the heading F_b⁻¹ gives a forward-pointing limb [deg]."""
        return heading_deg(rotation_matrix(conjugate(self.frame))[:, 0])

    @property
    def mount_roll_deg(self) -> float:
        """Rotation of the band about the limb axis [deg]:
        where its z axis points around the limb."""
        z = rotation_matrix(self.mount)[:, 2]
        return float(np.degrees(np.arctan2(-z[1], z[2])))

    @property
    def mount_tilt_deg(self) -> float:
        """Angle between the band's x axis and the limb axis [deg]
        (about 0, or 180 if worn reversed)."""
        return float(np.degrees(np.arccos(np.clip(rotation_matrix(self.mount)[0, 0], -1.0, 1.0))))


@dataclass(frozen=True)
class ArmAlignment:
    """Both bands' alignments."""

    upper: BandAlignment = field(default_factory=BandAlignment)
    forearm: BandAlignment = field(default_factory=BandAlignment)

    def band(self, band: Band) -> BandAlignment:
        return self.upper if band is Band.UPPER else self.forearm

    def correct(self, q_upper, q_forearm) -> tuple[np.ndarray, np.ndarray]:
        """(Q_U, Q_F) in Σ_S from the two measurements."""
        return self.upper.correct(q_upper), self.forearm.correct(q_forearm)

    def with_heading_corrections(
        self, delta_upper_deg: float, delta_forearm_deg: float
    ) -> ArmAlignment:
        return ArmAlignment(
            self.upper.with_heading_correction(delta_upper_deg),
            self.forearm.with_heading_correction(delta_forearm_deg),
        )
