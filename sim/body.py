"""The person's arm as the world has it, not as the kinematics assumes it.

The script says where the person means the wrist to be (Σ_S: the world frame the shoulder centre
occupied in the reference pose; x forward, y left, z up). The body then differs from the estimator's
two rigid segments from a fixed shoulder (``common.arm_model``) in every way the profile asks
(``sim.profile.SensorProfile``; sources and magnitudes in docs/tracking.md, "Error sources"):

- segment lengths: the person's true l_U, l_F are the typed ones plus a tape-measure error
  (``segment_length_error_mm``, drawn once);
- the shoulder centre moves: it rises ``shoulder_rise_mm_per_deg`` (this person's value, drawn
  within ± the spread) per degree of upper-arm elevation above the reference pose's 90°
  (scapulohumeral rhythm: the scapula rotates upward with the arm and carries the glenoid), and the
  trunk sways horizontally (``trunk_sway_mm``);
- the hand drifts slowly on every axis (``hand_drift_mm``), holds included;
- while the person holds the reference pose, each segment is off it by a small fixed rotation
  (``calibration_pose_deg``), which fades out during the move to the shape's start;
- the wrist pronates and supinates (``pronation_rms_deg``); the forearm band, on the proximal
  forearm, sees ``forearm_pronation_follow`` of it; the upper-arm band, on soft tissue, follows
  ``upper_axial_follow`` of the humerus' axial rotation (its twist from the reference pose);
- tremor: the whole arm sways about the shoulder (``sim.sensor_model.Tremor``).

The elbow keeps the natural elbow-down swivel of ``sim.arm_ik``, solved for the wrist relative to
where the shoulder is. Ground truth: the wrist reached (shoulder + eq. 2 of the true segments) and
the hand's orientation (the distal forearm, pronation included).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.quaternion import from_rotation, to_rotation
from sim.arm_ik import arm_orientations
from sim.paths import min_jerk
from sim.profile import SensorProfile
from sim.script import MOVE_END_S, MOVE_START_S, OperatorScript
from sim.sensor_model import SineWander, Tremor

_Z = np.array([0.0, 0.0, 1.0])
#: Upper-arm elevation of the reference pose (straight forward) [deg].
REFERENCE_ELEVATION_DEG = 90.0
HAND_DRIFT_BAND_HZ = (0.05, 0.3)
PRONATION_BAND_HZ = (0.1, 0.5)
#: Step of the central differences that give each band's linear acceleration [s].
ACCEL_STEP_S = 0.005


def true_arm(typed: ArmModel, profile: SensorProfile, rng: np.random.Generator) -> ArmModel:
    """The person's segment lengths: the typed ones plus the tape-measure error."""
    if not profile.segment_length_error_mm:
        return typed
    du, df = rng.normal(0.0, profile.segment_length_error_mm * 1e-3, 2)
    return ArmModel(typed.upper_arm_m + du, typed.forearm_m + df)


def _twist_rad(q: np.ndarray) -> np.ndarray:
    """Twist of each rotation (n, 4) about its own x axis (swing-twist decomposition) [rad]."""
    return 2.0 * np.arctan2(q[:, 1], q[:, 0])


@dataclass
class BodyPose:
    """The body at n instants: Σ_S positions [m] and orientations (w, x, y, z)."""

    shoulder_m: np.ndarray  # (n, 3) shoulder centre
    wrist_m: np.ndarray  # (n, 3) wrist reached (ground truth)
    q_upper: np.ndarray  # (n, 4) humerus frame (x along it)
    q_forearm: np.ndarray  # (n, 4) forearm frame, elbow hinge only (no pronation)
    q_hand: np.ndarray  # (n, 4) distal forearm: q_forearm turned by the pronation (ground truth)
    q_upper_band: np.ndarray  # (n, 4) where the upper-arm band's body points (soft tissue)
    q_forearm_band: (
        np.ndarray
    )  # (n, 4) where the forearm band's body points (part of the pronation)
    upper_band_m: np.ndarray  # (n, 3) band positions (segment midpoints), for their accelerations
    forearm_band_m: np.ndarray


class Body:
    """The simulated person's arm following a script (see the module doc)."""

    def __init__(self, script: OperatorScript, profile: SensorProfile, rng: np.random.Generator):
        """``script`` is the person's, on their true arm (:func:`true_arm`)."""
        self.script = script
        self.arm = script.arm
        self.profile = p = profile
        self.tremor = Tremor(p, rng, self.arm.reach_m)
        self.shoulder_rise_m_per_deg = 1e-3 * (
            p.shoulder_rise_mm_per_deg + rng.uniform(-1, 1) * p.shoulder_rise_spread_mm_per_deg
        )
        self._sway = SineWander(rng, p.trunk_sway_mm * 1e-3, p.trunk_sway_band_hz, axes=2)
        self._drift = SineWander(rng, p.hand_drift_mm * 1e-3, HAND_DRIFT_BAND_HZ)
        self._pronation = SineWander(
            rng, np.radians(p.pronation_rms_deg), PRONATION_BAND_HZ, axes=1
        )
        sigma = np.radians(p.calibration_pose_deg)
        self._pose_error = Rotation.from_rotvec(rng.normal(0.0, sigma, (2, 3)))  # upper, forearm

    def pose(self, t_s) -> BodyPose:
        """The body at times ``t_s`` [s from the person's start]."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        arm = self.arm
        intended = self.script.wrist_position(t) + self._drift(t)
        sway = np.column_stack([self._sway(t), np.zeros(len(t))])
        shoulder = sway
        if self.shoulder_rise_m_per_deg:
            # One fixed-point step: the elevation with the swayed shoulder sets the rise.
            q_u, _ = arm_orientations(arm, intended - shoulder)
            elevation = np.degrees(
                np.arccos(np.clip(-to_rotation(q_u).apply([1.0, 0.0, 0.0])[:, 2], -1, 1))
            )
            shoulder = (
                shoulder
                + self.shoulder_rise_m_per_deg * (elevation - REFERENCE_ELEVATION_DEG)[:, None] * _Z
            )
        q_u, q_f = arm_orientations(arm, intended - shoulder)
        r_u, r_f = to_rotation(q_u), to_rotation(q_f)
        if self.profile.calibration_pose_deg:
            held = 1.0 - min_jerk((t - MOVE_START_S) / (MOVE_END_S - MOVE_START_S))
            rv = self._pose_error.as_rotvec()
            r_u = Rotation.from_rotvec(held[:, None] * rv[0]) * r_u
            r_f = Rotation.from_rotvec(held[:, None] * rv[1]) * r_f
        sway_rot = self.tremor.rotation(t)
        r_u, r_f = sway_rot * r_u, sway_rot * r_f
        elbow = shoulder + r_u.apply([arm.upper_arm_m, 0.0, 0.0])
        wrist = elbow + r_f.apply([arm.forearm_m, 0.0, 0.0])
        pronation = self._pronation(t)[:, 0]
        q_u, q_f = from_rotation(r_u), from_rotation(r_f)
        twist = _twist_rad(q_u)
        q_ub = from_rotation(
            r_u
            * Rotation.from_rotvec(
                np.outer(-(1.0 - self.profile.upper_axial_follow) * twist, [1, 0, 0])
            )
        )
        q_fb = from_rotation(
            r_f
            * Rotation.from_rotvec(
                np.outer(self.profile.forearm_pronation_follow * pronation, [1, 0, 0])
            )
        )
        q_h = from_rotation(r_f * Rotation.from_rotvec(np.outer(pronation, [1, 0, 0])))
        return BodyPose(
            shoulder,
            wrist,
            q_u,
            q_f,
            q_h,
            q_ub,
            q_fb,
            shoulder + r_u.apply([arm.upper_arm_m / 2, 0.0, 0.0]),
            elbow + r_f.apply([arm.forearm_m / 2, 0.0, 0.0]),
        )

    def band_accelerations(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """Linear accelerations of the two bands (n, 3) [m/s², Σ_S] by central differences."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        h = ACCEL_STEP_S
        before, now, after = self.pose(t - h), self.pose(t), self.pose(t + h)
        return tuple(
            (a - 2 * n + b) / h**2
            for a, n, b in (
                (after.upper_band_m, now.upper_band_m, before.upper_band_m),
                (after.forearm_band_m, now.forearm_band_m, before.forearm_band_m),
            )
        )
