"""The guided procedure on the virtual operator (bands turned on the limbs), the calibration file,
and the kinematics pipeline using a saved calibration instead of the start-up one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from common.arm_model import ArmModel
from schemas.messages import Band
from services.kinematics import calibration_file
from services.kinematics.pairing import ImuPairer
from services.kinematics.pipeline import KinematicsPipeline
from services.kinematics.procedure import GuidedCalibration, Step
from sim.calibration_poses import CalibrationPoseScript
from sim.virtual import VirtualOperator, make_script

ARM = ArmModel()
MS = 1_000_000


class Clock:
    def __init__(self):
        self.t_ns = 10**18

    def __call__(self) -> int:
        return self.t_ns


def run_device(device: VirtualOperator, clock: Clock, seconds: float, on_sample) -> None:
    """Advance simulated time in 10 ms steps, handing
    every delivered IMU sample to ``on_sample``."""
    device.connect()
    end = device.t0_ns + int(seconds * 1e9)
    while clock.t_ns < end:
        clock.t_ns += 10 * MS
        reading = device.read()
        for s in reading.imu:
            on_sample(s)
        for t in reading.truth:
            on_sample(t)


def guided_calibration(
    seed: int, seconds: float = 12.0, script=None
) -> tuple[GuidedCalibration, VirtualOperator, list]:
    clock = Clock()
    device = VirtualOperator(script or CalibrationPoseScript(ARM), "worn", seed, clock=clock)
    procedure, pairer, steps = GuidedCalibration(), ImuPairer(), []

    def on_sample(s):
        if not hasattr(s, "band"):
            return
        add = pairer.add_upper if s.band is Band.UPPER else pairer.add_forearm
        for pair in add(s.source_ts_ns, s.quaternion):
            step = procedure.add(pair.source_ts_ns, pair.q_upper, pair.q_forearm)
            if step is not None:
                steps.append((step, (pair.source_ts_ns - device.t0_ns) / 1e9))

    run_device(device, clock, seconds, on_sample)
    return procedure, device, steps


@pytest.fixture(scope="module")
def calibrated_seed3():
    return guided_calibration(3)


@pytest.mark.parametrize("seed", [3, 11])
def test_guided_calibration_finds_the_virtual_operators_offsets_and_mounts(seed, calibrated_seed3):
    procedure, device, steps = calibrated_seed3 if seed == 3 else guided_calibration(seed)
    assert [s for s, _ in steps] == [Step.FORWARD, Step.DONE]
    assert (
        1.9 <= steps[0][1] < 4.0 and 7.4 <= steps[1][1] < 9.0
    )  # each pose captured after 2 s of stillness
    result = procedure.result
    assert result.problems() == []
    for band in Band:
        imu, estimate = device.imus[band], result.alignment.band(band)
        true_heading = imu.yaw_offset_deg + imu.drift_rate_deg_per_s * steps[1][1]
        assert estimate.heading_offset_deg == pytest.approx(true_heading, abs=0.3)
        assert estimate.mount_roll_deg == pytest.approx(imu.mount_roll_deg, abs=0.3)
        assert abs(imu.mount_roll_deg) > 0.5  # the profile did turn the bands
        assert estimate.mount_tilt_deg < 0.6  # the hanging arm leans 0.2° forward


def test_the_forward_pose_is_not_taken_before_the_arm_has_moved():
    script = CalibrationPoseScript(ARM, hang_s=30.0)  # the operator never raises the arm
    procedure, _, steps = guided_calibration(5, seconds=9.0, script=script)
    assert (
        [s for s, _ in steps] == [Step.FORWARD]
        and procedure.step is Step.FORWARD
        and procedure.result is None
    )


def test_calibration_file_round_trip_in_the_config_folder(tmp_path, monkeypatch, calibrated_seed3):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    procedure, _, _ = calibrated_seed3
    data = calibration_file.CalibrationFile.from_result("alice", procedure.result)
    path = calibration_file.save(data, calibration_file.default_path("alice"))
    assert path == tmp_path / "armband-teleop" / "calibration" / "alice.json"
    assert not list(path.parent.glob("*.tmp"))
    loaded = calibration_file.load(path)
    assert loaded == data
    np.testing.assert_allclose(
        loaded.alignment().forearm.mount, procedure.result.alignment.forearm.mount, atol=1e-12
    )
    raw = json.loads(path.read_text())
    raw["upper"]["mount"] = [1.0, 1.0, 0.0, 0.0]  # not a unit quaternion
    path.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="upper.mount"):
        calibration_file.load(path)
    with pytest.raises(ValueError, match="cannot read"):
        calibration_file.load(tmp_path / "nobody.json")


def wrist_errors(pipeline: KinematicsPipeline, seed: int) -> np.ndarray:
    """Wrist position error [m] of the pipeline tracing the square,
    from engage to the path's end."""
    clock = Clock()
    script = make_script(ARM, "square")
    device = VirtualOperator(script, "worn", seed, clock=clock)
    estimated, truth = {}, {}

    def on_sample(s):
        if hasattr(s, "band"):
            for inc in pipeline.add_sample(s.band, s.source_ts_ns, s.quaternion):
                estimated[inc.source_ts_ns] = inc.wrist_position_m
        else:
            truth[s.source_ts_ns] = s.wrist_position_m

    run_device(device, clock, script.path_end_s, on_sample)
    t_truth = np.array(sorted(truth))
    stamps = [t for t in sorted(estimated) if t - device.t0_ns > 6.5e9]
    true_at = np.column_stack(
        [np.interp(stamps, t_truth, [truth[t][i] for t in t_truth]) for i in range(3)]
    )
    return np.linalg.norm(np.array([estimated[t] for t in stamps]) - true_at, axis=1)


def test_kinematics_with_the_saved_calibration_tracks_the_turned_bands(calibrated_seed3):
    """Same simulated person (seed): calibrated with the two poses, then tracing the square. The
    start-up one-pose calibration, blind to the mounts, is far off."""
    procedure, _, _ = calibrated_seed3
    # the `worn` world's shoulder does not move: the shoulder model off, so the mounts alone count
    with_file = wrist_errors(
        KinematicsPipeline(ARM, alignment=procedure.result.alignment, shoulder_rise_m_per_deg=0.0),
        seed=3,
    )
    one_pose = wrist_errors(KinematicsPipeline(ARM, shoulder_rise_m_per_deg=0.0), seed=3)
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    assert rms(with_file) < 0.006, rms(with_file)
    assert rms(one_pose) > 3 * rms(with_file), (rms(one_pose), rms(with_file))
