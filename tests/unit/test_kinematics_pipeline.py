"""Pairing, calibration and the whole kinematics pipeline (pure logic, no bus)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.quaternion import IDENTITY, angle_between
from schemas.messages import Band
from services.kinematics.calibration import ReferencePoseCalibration
from services.kinematics.pairing import ImuPairer, slerp
from services.kinematics.pipeline import KinematicsPipeline
from sim.virtual import VirtualOperator, make_script

MS = 1_000_000
ARM = ArmModel()


def _q(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def _yaw(deg: float) -> Rotation:
    return Rotation.from_euler("z", deg, degrees=True)


# -- calibration ---------------------------------------------------------------------------------
@pytest.mark.parametrize("yaw_u, yaw_f", [(25.0, -12.0), (-30.0, 30.0), (0.0, 7.5)])
def test_calibration_recovers_known_yaw_offsets(yaw_u, yaw_f):
    rng = np.random.default_rng(0)
    cal = ReferencePoseCalibration(duration_s=1.0)
    noise = lambda: Rotation.from_rotvec(rng.normal(0, np.radians(0.3), 3))  # noqa: E731
    result = None
    for k in range(60):  # 50 Hz: the sample at 1.0 s closes the window
        result = (
            cal.add(k * 20 * MS, _q(_yaw(yaw_u) * noise()), _q(_yaw(yaw_f) * noise())) or result
        )
    assert result is not None and result.samples == 50
    # C_b = R_ref ⊗ mean^-1 undoes the offset: C_b ≈ Rz(-yaw).
    assert angle_between(_q(result.offset_upper), _q(_yaw(-yaw_u))) < np.radians(0.2)
    assert angle_between(_q(result.offset_forearm), _q(_yaw(-yaw_f))) < np.radians(0.2)
    np.testing.assert_allclose(result.yaw_deg, (-yaw_u, -yaw_f), atol=0.2)
    assert result.still
    # Corrected = C_b ⊗ Q_meas: any pose measured through the offset comes back to the truth.
    true_u, true_f = (
        Rotation.from_euler("yz", [40, 20], degrees=True),
        Rotation.from_euler("y", -80, degrees=True),
    )
    q_u, q_f = cal.correct(_q(_yaw(yaw_u) * true_u), _q(_yaw(yaw_f) * true_f))
    assert angle_between(q_u, _q(true_u)) < np.radians(0.2)
    assert angle_between(q_f, _q(true_f)) < np.radians(0.2)


def test_calibration_flags_an_operator_who_moved():
    cal = ReferencePoseCalibration(duration_s=0.2)
    result = None
    for k in range(12):
        result = cal.add(k * 20 * MS, _q(_yaw(3.0 * k)), IDENTITY) or result
    assert result is not None and not result.still


def test_calibration_needs_a_positive_window():
    with pytest.raises(ValueError):
        ReferencePoseCalibration(0.0)
    with pytest.raises(RuntimeError):
        ReferencePoseCalibration(1.0).correct(IDENTITY, IDENTITY)


# -- pairing -------------------------------------------------------------------------------------
def test_slerp_matches_scipy():
    from scipy.spatial.transform import Slerp

    rotations = Rotation.random(20, random_state=11)
    close = rotations[:10] * Rotation.from_rotvec(np.full((10, 3), 1e-4))  # the near-equal branch
    for r0, r1 in [(rotations[i], rotations[i + 10]) for i in range(10)] + list(
        zip(rotations[:10], close)
    ):
        for fraction in (0.0, 0.3, 0.5, 1.0):
            expected = Slerp([0, 1], Rotation.concatenate([r0, r1]))(fraction)
            q0, q1 = _q(r0), -_q(r1)  # the sign of q1 must not matter
            assert angle_between(slerp(q0, q1, fraction), _q(expected)) < 1e-7


def test_pairing_slerps_the_upper_arm_to_the_forearm_time():
    pairer = ImuPairer()
    # Upper arm turning at a constant rate about z, sampled 10 ms out of phase with the forearm.
    rate_deg_per_ms = 0.05
    upper = lambda ts: _q(_yaw(rate_deg_per_ms * ts / MS))  # noqa: E731
    pairs = []
    for k in range(10):
        pairs += pairer.add_upper(k * 20 * MS, upper(k * 20 * MS))
        pairs += pairer.add_forearm(k * 20 * MS + 10 * MS, IDENTITY)
    assert len(pairs) == 9  # the last forearm sample waits for the next upper-arm sample
    for pair in pairs:
        assert angle_between(pair.q_upper, upper(pair.source_ts_ns)) < 1e-9
    assert pairer.counts["paired_interpolated"] == 9


def test_pairing_holds_the_newest_upper_sample_after_waiting():
    pairer = ImuPairer(max_wait_s=0.02)
    assert pairer.add_upper(0, IDENTITY) == []
    assert pairer.add_forearm(5 * MS, IDENTITY) == []  # waits: an upper sample at >= 5 ms may come
    pairs = pairer.add_forearm(25 * MS, IDENTITY)  # the forearm is 20 ms ahead: stop waiting
    assert [p.source_ts_ns for p in pairs] == [5 * MS]
    assert pairer.counts["paired_held"] == 1
    never_wait = ImuPairer(max_wait_s=0.0)
    never_wait.add_upper(0, IDENTITY)
    assert len(never_wait.add_forearm(5 * MS, IDENTITY)) == 1


def test_pairing_drops_stale_duplicate_and_unpaired_samples():
    pairer = ImuPairer(max_wait_s=0.0, max_gap_s=0.1)
    pairer.add_upper(100 * MS, IDENTITY)
    assert len(pairer.add_forearm(100 * MS, IDENTITY)) == 1
    assert pairer.add_forearm(100 * MS, IDENTITY) == []  # duplicate
    assert pairer.add_forearm(60 * MS, IDENTITY) == []  # stale
    assert pairer.add_upper(100 * MS, IDENTITY) == []  # duplicate
    assert pairer.add_upper(80 * MS, IDENTITY) == []  # stale
    assert pairer.add_forearm(400 * MS, IDENTITY) == []  # upper arm silent for 300 ms: unpaired
    assert pairer.counts == {
        "paired_exact": 1,
        "dropped_duplicate_forearm": 1,
        "dropped_stale_forearm": 1,
        "dropped_duplicate_upper": 1,
        "dropped_stale_upper": 1,
        "dropped_unpaired": 1,
    }


# -- the pipeline ----------------------------------------------------------------------------------
def _feed(pipeline, samples):
    out = []
    for band, ts, q in samples:
        out += pipeline.add_sample(band, ts, q)
    return out


def _stream(t_ms: int, q_u, q_f):
    return [(Band.UPPER, t_ms * MS, q_u), (Band.FOREARM, t_ms * MS, q_f)]


def test_pipeline_calibrates_then_publishes_increments_and_recalibrates_on_request():
    offset_u, offset_f = _yaw(20), _yaw(-15)
    pipeline = KinematicsPipeline(ARM, calibration_s=0.1)
    samples = []
    for t in range(0, 120, 20):  # reference pose, as measured through the offsets
        samples += _stream(t, _q(offset_u), _q(offset_f))
    bent = Rotation.from_euler("y", -90, degrees=True)  # elbow at 90°, forearm up
    samples += _stream(120, _q(offset_u), _q(offset_f * bent))
    incs = _feed(pipeline, samples)
    assert [i.first for i in incs] == [True, False]  # nothing during the 0.1 s window
    np.testing.assert_allclose(incs[0].wrist_position_m, (0.55, 0, 0), atol=1e-9)
    np.testing.assert_allclose(incs[1].delta_p_m, (-0.25, 0, 0.25), atol=1e-9)
    np.testing.assert_allclose(incs[1].wrist_position_m, (0.30, 0, 0.25), atol=1e-9)
    assert incs[1].source_ts_ns == 120 * MS

    # CALIBRATE: a new window, then a new chain (first=True) measured with the new offsets.
    pipeline.request_calibration()
    new_offset = _yaw(45)
    samples = []
    for t in range(140, 280, 20):
        samples += _stream(t, _q(new_offset), _q(new_offset))
    incs = _feed(pipeline, samples)
    assert incs[0].first
    np.testing.assert_allclose(incs[-1].wrist_position_m, (0.55, 0, 0), atol=1e-9)
    assert pipeline.counts["calibrations"] == 2


def test_pipeline_drops_unusable_samples_and_never_outputs_nan():
    pipeline = KinematicsPipeline(ARM, calibration_s=0.02)
    bad = [(0.0, float("nan"), 0.0, 0.0), (0.1, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
    for q in bad:
        assert pipeline.add_sample(Band.UPPER, 0, q) == []
    incs = _feed(pipeline, [s for t in range(0, 200, 20) for s in _stream(t, IDENTITY, IDENTITY)])
    assert pipeline.counts["dropped_unusable"] == len(bad)
    assert incs and all(i.is_finite() for i in incs)


def test_a_sample_repeated_or_older_than_its_band_newest_is_dropped():
    pipeline = KinematicsPipeline(ARM, calibration_s=0.02)
    for k in range(6):
        for band in (Band.UPPER, Band.FOREARM):
            pipeline.add_sample(band, k * 20 * MS, IDENTITY, seq=k)
    assert pipeline.add_sample(Band.FOREARM, 100 * MS, IDENTITY, seq=5) == []  # duplicate
    assert pipeline.add_sample(Band.FOREARM, 60 * MS, IDENTITY, seq=9) == []  # stale stamp
    counts = pipeline.counters()
    assert counts["dropped_duplicate_forearm"] == 1 and counts["dropped_stale_forearm"] == 1
    assert not any(counts.get(f"dropped_{k}_upper") for k in ("duplicate", "stale"))


def test_pipeline_on_the_virtual_operator_with_the_paper_profile():
    """The service's logic on the simulated bands: offsets found, the wrist path followed."""
    clock = [0]
    device = VirtualOperator(make_script(ARM, "circle"), "paper", seed=5, clock=lambda: clock[0])
    device.connect()
    pipeline = KinematicsPipeline(
        ARM, shoulder_rise_m_per_deg=0.0
    )  # the paper's world: a fixed shoulder
    incs, truth = [], []
    while clock[0] < 12e9:
        clock[0] = device.next_due_ns()
        reading = device.read()
        for s in reading.imu:
            incs += pipeline.add_sample(s.band, s.source_ts_ns, s.quaternion)
        truth += reading.truth
    yaw_u, yaw_f = pipeline.last_calibration.yaw_deg
    assert abs(yaw_u + device.imus[Band.UPPER].yaw_offset_deg) < 0.5
    assert abs(yaw_f + device.imus[Band.FOREARM].yaw_offset_deg) < 0.5
    t_truth = np.array([t.source_ts_ns for t in truth])
    p_truth = np.array([t.wrist_position_m for t in truth])
    t_inc = np.array([i.source_ts_ns for i in incs])
    p_inc = np.array([i.wrist_position_m for i in incs])
    # The increments carry the sampling instants estimated from the arrival stamps: the link's
    # smallest delay (8 ms) later than the truth's.
    expected = np.column_stack(
        [np.interp(t_inc - 8_000_000, t_truth, p_truth[:, k]) for k in range(3)]
    )
    error = np.linalg.norm(p_inc - expected, axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.006  # noise 0.3°/axis: ~2 mm per axis
    assert len(incs) > 0.9 * (12 - 1) * 50  # at the IMU rate, minus the 1 % lost
