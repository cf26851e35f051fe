"""The simulated world apart from the estimator: profiles, the person's body, arrival stamps."""

import json

import numpy as np
import pytest

from common.arm_model import ArmModel
from services.kinematics.sample_clock import SampleClock
from services.kinematics.shoulder import elevation_deg, shoulder_offset_m
from sim.body import Body, true_arm
from sim.profile import PROFILES, load_profile
from sim.sensor_model import BluetoothLink
from sim.virtual import VirtualOperator, make_script

MS = 1_000_000


def test_profile_file_with_a_base_and_clear_errors(tmp_path):
    good = tmp_path / "mine.yaml"
    good.write_text("base: realistic\ntrunk_sway_mm: 5.0\n")
    profile = load_profile(good)
    assert profile.name == "mine" and profile.trunk_sway_mm == 5.0
    assert profile.shoulder_rise_mm_per_deg == PROFILES["realistic"].shoulder_rise_mm_per_deg
    unknown = tmp_path / "bad.json"
    unknown.write_text(json.dumps({"trunk_sway": 5.0}))
    with pytest.raises(ValueError, match="trunk_sway.*not permitted"):
        load_profile(unknown)
    out_of_range = tmp_path / "range.yaml"
    out_of_range.write_text("loss_probability: 1.5\n")
    with pytest.raises(ValueError, match="loss_probability"):
        load_profile(out_of_range)
    with pytest.raises(ValueError, match="unknown base"):
        (tmp_path / "b.yaml").write_text("base: nope\n")
        load_profile(tmp_path / "b.yaml")


def test_ideal_body_is_the_estimators_arm_and_realistic_is_not():
    script = make_script(ArmModel(), "square")
    ideal = Body(script, PROFILES["ideal"], np.random.default_rng(0))
    t = np.linspace(0, 16, 400)
    pose = ideal.pose(t)
    np.testing.assert_allclose(pose.wrist_m, script.wrist_position(t), atol=1e-12)
    np.testing.assert_allclose(pose.shoulder_m, 0.0)
    rng = np.random.default_rng(1)
    person = true_arm(ArmModel(), PROFILES["realistic"], rng)
    assert person != ArmModel()
    profile = PROFILES["realistic"].with_changes(
        trunk_sway_mm=0.0, calibration_pose_deg=0.0, tremor_rms_mm=0.0
    )
    realistic = Body(make_script(person, "square"), profile, rng)
    pose = realistic.pose(t)
    # The shoulder rises with the upper arm's elevation (it has left the reference pose),
    # at this person's rate.
    elevation = np.array([elevation_deg(q) for q in pose.q_upper])
    moved = np.abs(elevation - 90.0) > 10
    np.testing.assert_allclose(
        pose.shoulder_m[moved, 2] / (elevation[moved] - 90.0),
        realistic.shoulder_rise_m_per_deg,
        rtol=0.1,
    )
    assert 0.3e-3 <= realistic.shoulder_rise_m_per_deg <= 0.7e-3


def test_samples_reach_the_pipeline_stamped_on_host_arrival_not_sampling():
    profile = PROFILES["realistic"]
    device = VirtualOperator(make_script(ArmModel(), "square"), profile, seed=3)
    clock = [0]
    device._clock = lambda: clock[0]
    device.connect()
    stamps, reads, bands = [], [], []
    while clock[0] < 3e9:
        clock[0] += MS  # read every millisecond, as a driver's callback would see them
        for s in device.read().imu:
            stamps.append(s.source_ts_ns)
            reads.append(clock[0])
            bands.append(s.band)
    # the receiving side's clock at delivery (samples delivered together share it)
    late = np.array(stamps) - np.array(reads)
    assert late.min() == 0 and late.max() < 10
    for band in set(bands):
        assert (np.diff([t for t, b in zip(stamps, bands) if b == band]) >= 0).all()
    # On a 50 Hz grid they would be 20 ms apart; arrivals bunch at connection events.
    gaps = np.diff(sorted(stamps))
    assert (gaps < 10).mean() > 0.05 and np.std(gaps) > 3 * MS


def test_sample_clock_recovers_the_sampling_grid_from_arrivals():
    profile = PROFILES["harsh"]
    link = BluetoothLink(profile, np.random.default_rng(0))
    period = 20 * MS * (1 + 0.01)  # a band clock 1 % slow
    clock = SampleClock()
    truth, retimed, arrivals = [], [], []
    for k in range(3000):
        for arrival, source in link.send(int(k * period), int(k * period)):
            truth.append(source)
            arrivals.append(arrival)
            retimed.append(clock.retime(arrival))
    error = (np.array(retimed) - np.array(truth)) / MS
    raw = (np.array(arrivals) - np.array(truth)) / MS
    settled = error[100:]
    # What is left: the link's smallest delay (a constant), the few samples after each loss (one
    # period early until the window sees it) and a few ms; the arrivals scatter far more.
    assert np.std(settled) < 0.7 * np.std(raw[100:])
    assert np.median(np.abs(settled - np.median(settled))) < 0.5 * np.median(
        np.abs(raw - np.median(raw))
    )
    assert np.all(np.diff(retimed) >= 0)


def test_shoulder_model_rises_with_elevation():
    forward = np.array([1.0, 0.0, 0.0, 0.0])
    assert elevation_deg(forward) == pytest.approx(90.0)
    np.testing.assert_allclose(shoulder_offset_m(forward), 0.0, atol=1e-15)
    up10 = np.array(
        [np.cos(np.radians(-5)), 0.0, np.sin(np.radians(-5)), 0.0]
    )  # pitched up 10° about y
    assert elevation_deg(up10) == pytest.approx(100.0)
    np.testing.assert_allclose(shoulder_offset_m(up10, 0.5e-3), [0, 0, 5e-3], atol=1e-12)
