"""The two-pose estimate (hanging, forward) of each band's heading offset and mount; the alignment
model; the one-pose calibration with and without a known mount."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.quaternion import angle_between, from_rotation, to_rotation
from services.kinematics.alignment import ArmAlignment, BandAlignment, yaw_quaternion
from services.kinematics.calibration import (
    CalibrationResult,
    ReferencePoseCalibration,
    estimate_band,
    estimate_two_pose,
)

MS = 1_000_000
HANG = Rotation.from_euler("y", 90, degrees=True)


def measure(
    heading_deg: float,
    limb: Rotation,
    mount: Rotation,
    n: int = 50,
    noise_deg: float = 0.0,
    seed: int = 0,
):
    """(n, 4) Q_meas = Rz(ψ) ⊗ Q_limb ⊗ M (⊗ noise)."""
    rng = np.random.default_rng(seed)
    noise = (
        Rotation.from_rotvec(rng.normal(0, np.radians(noise_deg), (n, 3)))
        if noise_deg
        else Rotation.identity(n)
    )
    return from_rotation(Rotation.from_euler("z", heading_deg, degrees=True) * limb * mount * noise)


def test_recovers_any_heading_and_mount_from_exact_poses():
    """Any mount (a band turned, tilted, even worn reversed), any heading; the hanging arm turned
    about the vertical and twisted about itself does not matter."""
    mounts = list(Rotation.random(6, random_state=7)) + [
        Rotation.from_euler("xz", [25, 180], degrees=True)
    ]
    for k, mount in enumerate(mounts):
        heading = -170.0 + 55.0 * k
        hang_pose = (
            Rotation.from_euler("z", 40.0 * k, degrees=True)
            * HANG
            * Rotation.from_euler("x", 15 * k, degrees=True)
        )
        band = estimate_band(
            measure(heading, hang_pose, mount), measure(heading, Rotation.identity(), mount)
        )
        a = band.alignment
        assert a.heading_offset_deg == pytest.approx(heading, abs=1e-6)
        assert angle_between(a.mount, from_rotation(mount)) < 1e-7
        # Corrected = the limb's true orientation, for any pose.
        for limb in Rotation.random(5, random_state=k):
            q = a.correct(measure(heading, limb, mount, n=1)[0])
            assert angle_between(q, from_rotation(limb)) < 1e-7
        assert band.problems("test") == [] and band.forward_elevation_deg == pytest.approx(
            0.0, abs=1e-6
        )


def test_mount_roll_and_tilt_are_reported_in_degrees():
    a = BandAlignment(
        yaw_quaternion(-20.0), from_rotation(Rotation.from_euler("x", 33, degrees=True))
    )
    assert (a.heading_offset_deg, a.mount_roll_deg, a.mount_tilt_deg) == pytest.approx(
        (20.0, 33.0, 0.0)
    )
    reversed_band = BandAlignment(mount=from_rotation(Rotation.from_euler("z", 180, degrees=True)))
    assert reversed_band.mount_tilt_deg == pytest.approx(180.0)
    with pytest.raises(ValueError):
        BandAlignment(frame=(2.0, 0.0, 0.0, 0.0))


def test_a_forward_arm_held_high_or_low_does_not_corrupt_the_roll():
    mount = Rotation.from_euler("x", -28, degrees=True)
    for elevation in (-12.0, 8.0):
        forward = Rotation.from_euler(
            "y", -elevation, degrees=True
        )  # +elevation: the arm points up
        band = estimate_band(measure(15.0, HANG, mount), measure(15.0, forward, mount))
        assert band.alignment.mount_roll_deg == pytest.approx(-28.0, abs=1e-6)
        assert band.alignment.heading_offset_deg == pytest.approx(15.0, abs=1e-6)
        assert band.forward_elevation_deg == pytest.approx(elevation, abs=1e-6)
    raised = estimate_band(
        measure(0.0, HANG, mount), measure(0.0, Rotation.from_euler("y", -35, degrees=True), mount)
    )
    assert "from horizontal" in " ".join(raised.problems("forearm"))


def test_noise_and_quantisation_cost_hundredths_of_a_degree():
    mount = Rotation.from_euler("x", 17, degrees=True)
    hang = np.round(measure(-8.0, HANG, mount, n=100, noise_deg=0.3, seed=1) * 16384) / 16384
    fwd = (
        np.round(measure(-8.0, Rotation.identity(), mount, n=100, noise_deg=0.3, seed=2) * 16384)
        / 16384
    )
    band = estimate_band(hang, fwd)
    assert band.alignment.heading_offset_deg == pytest.approx(-8.0, abs=0.15)
    assert angle_between(band.alignment.mount, from_rotation(mount)) < np.radians(0.15)


def test_moving_during_a_pose_is_reported():
    mount = Rotation.identity()
    sway = Rotation.from_euler("y", np.linspace(0, 12, 50)[:, None], degrees=True)
    moving_hang = from_rotation(HANG * sway)
    result = estimate_two_pose(
        moving_hang,
        measure(0, HANG, mount),
        measure(0, Rotation.identity(), mount),
        measure(0, Rotation.identity(), mount),
    )
    problems = result.problems()
    assert len(problems) == 1 and "upper-arm band moved during the hanging pose" in problems[0]


def test_one_pose_calibration_is_wrong_off_the_reference_pose_unless_the_mount_is_known():
    """The start-up calibration cannot see the mount: it turns every other pose's axes by it."""
    mount = Rotation.from_euler("x", 30, degrees=True)
    flexed = Rotation.from_euler("y", -60, degrees=True)  # a segment raised 60°
    ref_u = measure(12.0, Rotation.identity(), mount)
    ref_f = measure(-5.0, Rotation.identity(), mount)
    for mounts, expect_exact in (
        (None, False),
        ((from_rotation(mount), from_rotation(mount)), True),
    ):
        cal = ReferencePoseCalibration(0.5, mounts=mounts)
        result = None
        for k in range(30):
            result = cal.add(k * 20 * MS, ref_u[k], ref_f[k]) or result
        q_u, _ = cal.correct(measure(12.0, flexed, mount, n=1)[0], ref_f[0])
        error_deg = np.degrees(angle_between(q_u, from_rotation(flexed)))
        assert (error_deg < 1e-6) if expect_exact else (error_deg > 10.0), error_deg
    # The same holds through the result's alignment (what the pipeline uses).
    assert isinstance(result.alignment, ArmAlignment)


def test_calibration_result_round_trips_through_json_with_its_mounts():
    mount = from_rotation(Rotation.from_euler("x", 21, degrees=True))
    result = CalibrationResult(
        50,
        to_rotation(yaw_quaternion(-10)),
        to_rotation(yaw_quaternion(4)),
        0.7,
        mount,
        from_rotation(Rotation.identity()),
    )
    back = CalibrationResult.from_json(result.to_json())
    assert back.samples == 50 and back.spread_deg == 0.7
    assert angle_between(back.alignment.upper.mount, mount) < 1e-12
    assert back.yaw_deg == pytest.approx(result.yaw_deg)
    cal = ReferencePoseCalibration()
    cal.restore(back)
    assert not cal.collecting and cal.calibrated
    with pytest.raises(KeyError):
        CalibrationResult.from_json({"samples": 1})
