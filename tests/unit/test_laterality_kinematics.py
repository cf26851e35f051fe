"""The left arm: eq. (2) of a mirrored pose, the left-armed virtual operator as the exact mirror
image of a right-armed one, the kinematics and the two-pose calibration on it, the swap check."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.quaternion import angle_between, from_rotation
from schemas.messages import Band
from services.kinematics import calibration_file
from services.kinematics.pairing import ImuPairer
from services.kinematics.pipeline import KinematicsPipeline
from services.kinematics.procedure import GuidedCalibration, Step
from sim.calibration_poses import CalibrationPoseScript
from sim.laterality import mirror_positions, mirror_quaternions
from sim.paths import SampledPath
from sim.script import OperatorScript
from sim.virtual import VirtualOperator
from teleop.calibrate import bands_swapped

ARM = ArmModel()
MS = 1_000_000
#: The sagittal mirror y -> -y.
M = np.diag([1.0, -1.0, 1.0])


class Clock:
    def __init__(self):
        self.t_ns = 10**18

    def __call__(self) -> int:
        return self.t_ns


def record(device: VirtualOperator, clock: Clock, seconds: float) -> dict[str, list]:
    """Every IMU sample, EMG chunk and truth sample the device delivers over ``seconds``."""
    device.connect()
    out = {"imu": [], "emg": [], "truth": []}
    end = device.t0_ns + int(seconds * 1e9)
    while clock.t_ns < end:
        clock.t_ns += 10 * MS
        reading = device.read()
        out["imu"] += reading.imu
        out["emg"] += reading.emg
        out["truth"] += reading.truth
    return out


def sweep_script(mirrored: bool) -> OperatorScript:
    """A wrist path to the operator's left and up (to the right and up if ``mirrored``)."""
    t = np.linspace(0.0, 4.0, 81)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 4.0)
    displacement = np.column_stack([0.05 * s, 0.15 * s, 0.10 * s])
    return OperatorScript(
        ARM, SampledPath(t, displacement @ M if mirrored else displacement), np.zeros(3)
    )


def test_eq2_of_a_mirrored_pose_is_the_mirrored_wrist():
    """A left arm in the mirror image of a right arm's pose: each limb frame is M·R·M (x along the
    segment, z up in the reference pose, both mirrored; y = z × x), so p_SW is M·p_SW."""
    rotations = Rotation.random(200, random_state=1)
    for r_u, r_f in zip(rotations[:100], rotations[100:]):
        q_u, q_f = from_rotation(r_u), from_rotation(r_f)
        left_u = from_rotation(Rotation.from_matrix(M @ r_u.as_matrix() @ M))
        left_f = from_rotation(Rotation.from_matrix(M @ r_f.as_matrix() @ M))
        # the world's mirror (sim.laterality) is that same frame
        assert angle_between(mirror_quaternions(q_u), left_u) < 1e-6
        np.testing.assert_allclose(
            ARM.wrist_position(left_u, left_f), M @ ARM.wrist_position(q_u, q_f), atol=1e-12
        )
    # the reference pose (straight forward, palm down) is its own mirror image
    np.testing.assert_allclose(mirror_quaternions([1.0, 0.0, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def mirrored_pair():
    """The same person (seed, profile) with the bands on the right arm drawing the mirrored path,
    and on the left arm drawing the path: one is the other's mirror image."""
    runs = {}
    for side, mirrored in (("right", True), ("left", False)):
        clock = Clock()
        device = VirtualOperator(sweep_script(mirrored), "realistic", 4, clock, arm_side=side)
        runs[side] = record(device, clock, 12.0)
    return runs


def test_the_left_armed_operator_is_the_mirror_image_of_the_right_armed_one(mirrored_pair):
    right, left = mirrored_pair["right"], mirrored_pair["left"]
    assert [(s.band, s.source_ts_ns) for s in left["imu"]] == [
        (s.band, s.source_ts_ns) for s in right["imu"]
    ]
    q_right = np.array([s.quaternion for s in right["imu"]])
    np.testing.assert_allclose(
        np.array([s.quaternion for s in left["imu"]]), mirror_quaternions(q_right), atol=1e-12
    )
    w_right = np.array([t.wrist_position_m for t in right["truth"]])
    w_left = np.array([t.wrist_position_m for t in left["truth"]])
    np.testing.assert_allclose(w_left, mirror_positions(w_right), atol=1e-12)
    assert w_left[-1, 1] > 0.12  # the left arm's path goes to the operator's left
    # EMG: the same muscles under the mirrored pods (the logo pod, 4 of 1-8, and pod 8 stay)
    emg_right = np.concatenate([c.samples for c in right["emg"]])
    emg_left = np.concatenate([c.samples for c in left["emg"]])
    np.testing.assert_array_equal(emg_left, emg_right[:, [6, 5, 4, 3, 2, 1, 0, 7]])


def wrist_path(samples: list) -> np.ndarray:
    """p_SW of every increment of the kinematics pipeline (start-up calibration) [m]."""
    pipeline = KinematicsPipeline(ARM)
    out = []
    for s in samples:
        out += [
            inc.wrist_position_m
            for inc in pipeline.add_sample(s.band, s.source_ts_ns, s.quaternion)
        ]
    return np.array(out)


def test_the_kinematics_sees_the_left_arm_as_the_mirror_image(mirrored_pair):
    """Same estimator, no arm given: the left arm's p_SW is the mirror of the right arm's, so the
    robot, following the wrist in Σ_S, moves to the left when the left arm does."""
    right = wrist_path(mirrored_pair["right"]["imu"])
    left = wrist_path(mirrored_pair["left"]["imu"])
    assert len(left) == len(right) > 400
    np.testing.assert_allclose(left, mirror_positions(right), atol=1e-9)
    # the wrist went 0.15 m to the operator's left (y), so did its estimate (realistic profile)
    truth = np.array([t.wrist_position_m for t in mirrored_pair["left"]["truth"]])
    assert truth[-1, 1] - truth[0, 1] > 0.12 and left[-1, 1] - left[0, 1] > 0.12


def two_pose(side: str, seed: int, seconds: float = 17.0):
    """The guided calibration of the left or right virtual operator (bands turned on the limbs),
    then the elbow bend of the swap check: (procedure, device, turn of each band [deg])."""
    clock = Clock()
    device = VirtualOperator(CalibrationPoseScript(ARM), "worn", seed, clock, arm_side=side)
    procedure, pairer = GuidedCalibration(), ImuPairer()
    run = record(device, clock, seconds)
    latest = {}
    for s in run["imu"]:
        t_s = (s.source_ts_ns - device.t0_ns) / 1e9
        if t_s < 13.9:  # the reference for the bend: the forward pose
            latest.setdefault("forward", {})[s.band] = s.quaternion
        latest.setdefault("bent", {})[s.band] = s.quaternion
        add = pairer.add_upper if s.band is Band.UPPER else pairer.add_forearm
        for pair in add(s.source_ts_ns, s.quaternion):
            procedure.add(pair.source_ts_ns, pair.q_upper, pair.q_forearm)
    turns = {b: np.degrees(angle_between(latest["forward"][b], latest["bent"][b])) for b in Band}
    return procedure, device, turns


@pytest.mark.parametrize("seed", [3, 8])
def test_the_two_pose_calibration_of_the_left_arm(seed):
    """The left arm's bands, turned on their limbs, found as on the right arm: mounts and headings
    are the mirror images of the right arm's (roll -φ, heading -ψ), as the world drew them; the
    elbow bend turns the forearm's band, not the upper arm's (no swap reported)."""
    procedure, device, turns = two_pose("left", seed)
    right, _, right_turns = two_pose("right", seed)
    assert procedure.step is Step.DONE and procedure.result.problems() == []
    for band in Band:
        imu, estimate = device.imus[band], procedure.result.alignment.band(band)
        assert estimate.mount_roll_deg == pytest.approx(-imu.mount_roll_deg, abs=0.3)
        assert abs(imu.mount_roll_deg) > 0.5  # the profile did turn the bands
        assert estimate.mount_tilt_deg < 0.6
        mirror = right.result.alignment.band(band)
        assert estimate.heading_offset_deg == pytest.approx(-mirror.heading_offset_deg, abs=1e-6)
        assert estimate.mount_roll_deg == pytest.approx(-mirror.mount_roll_deg, abs=1e-6)
        assert angle_between(estimate.mount, mirror_quaternions(mirror.mount)) < 1e-6
    assert turns[Band.FOREARM] > 60 > turns[Band.UPPER]
    assert not bands_swapped(turns[Band.UPPER], turns[Band.FOREARM])
    assert turns == pytest.approx(right_turns, abs=1e-6)


def test_a_calibration_of_one_arm_is_refused_for_the_other(tmp_path):
    procedure, _, _ = two_pose("left", 3, seconds=10.0)
    data = calibration_file.CalibrationFile.from_result("lefty", procedure.result, "left")
    path = calibration_file.save(data, tmp_path / "lefty.json")
    loaded = calibration_file.load(path)
    assert loaded.arm == "left"
    loaded.alignment("left")
    with pytest.raises(ValueError, match="left arm, the bands are on the right arm"):
        loaded.alignment("right")


def test_the_side_defaults_to_the_saved_assignment(tmp_path, monkeypatch):
    import typer

    from services.ingest import assignment
    from teleop.arm_side import resolve_arm

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    assert resolve_arm(None) == "right"  # nothing saved
    assignment.save(assignment.BandAssignment(upper_address="A", forearm_address="B", arm="left"))
    assert resolve_arm(None) == "left" and resolve_arm("right") == "right"
    with pytest.raises(typer.BadParameter):
        resolve_arm("both")
