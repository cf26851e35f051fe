"""Lab Streaming Layer on loopback: real pylsl outlets read by our inlet device."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pylsl
import pytest
from scipy.spatial.transform import Rotation

from schemas.messages import Band
from services.ingest.devices.lsl import LslInlet, epoch_minus_lsl_ns, stream_info, stream_name


def unique_prefix() -> str:
    """Other test runs on this network may have outlets too: never share a name."""
    return f"test-{uuid.uuid4().hex[:10]}"


def read_until(device, condition, timeout_s=5.0):
    """Accumulate readings until ``condition(imu, emg)``."""
    imu, emg = [], []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        reading = device.read()
        imu += reading.imu
        emg += reading.emg
        if condition(imu, emg):
            break
        time.sleep(0.01)
    return imu, emg


def test_inlet_reads_a_third_party_producer_with_epoch_timestamps():
    prefix = unique_prefix()
    upper = pylsl.StreamOutlet(stream_info(prefix, "upper", "t/u"))
    forearm = pylsl.StreamOutlet(stream_info(prefix, "forearm", "t/f"))
    # Another producer's EMG stream in float32 (e.g. scaled): rounded and clipped to counts.
    emg_out = pylsl.StreamOutlet(
        pylsl.StreamInfo(stream_name(prefix, "emg"), "EMG", 8, 200.0, pylsl.cf_float32, "t/e")
    )
    device = LslInlet(prefix, resolve_timeout_s=3.0)
    device.connect()
    try:
        q = Rotation.random(5, random_state=2).as_quat(scalar_first=True)
        t0 = pylsl.local_clock() - 0.5
        for k in range(5):
            upper.push_sample(q[k].tolist(), t0 + 0.02 * k)
            forearm.push_sample((-q[k]).tolist(), t0 + 0.02 * k + 0.007)
        forearm.push_sample([0.5, 0.0, 0.0, 0.0], t0 + 0.2)  # not a unit quaternion: dropped
        values = np.tile(np.arange(8, dtype=float), (70, 1)) * 40.4 - 140.0  # -140 .. 142.8
        emg_out.push_chunk(values.tolist(), (t0 + 0.005 * np.arange(70)).tolist())
        imu, emg = read_until(
            device, lambda i, e: len(i) >= 10 and sum(len(c.samples) for c in e) >= 70
        )
        offset_ns = epoch_minus_lsl_ns()
    finally:
        device.disconnect()
    ups = [s for s in imu if s.band is Band.UPPER]
    fores = [s for s in imu if s.band is Band.FOREARM]
    assert len(ups) == 5 and len(fores) == 5
    np.testing.assert_allclose([s.quaternion for s in ups], q, atol=1e-6)
    expected_ns = (t0 + 0.02 * np.arange(5)) * 1e9 + offset_ns
    np.testing.assert_allclose(
        [s.source_ts_ns for s in ups], expected_ns, atol=1e6
    )  # same clock, 1 ms
    assert device.counts["lsl_bad_quaternion_forearm"] == 1
    frames = [c.samples for c in emg]
    assert max(len(f) for f in frames) <= 64  # split into EmgFrame-sized chunks
    counts = np.concatenate(frames)
    assert counts.dtype == np.int8 and counts.shape == (70, 8)
    np.testing.assert_array_equal(counts[0], np.clip(np.round(values[0]), -128, 127))
    assert emg[-1].source_ts_ns == pytest.approx((t0 + 0.005 * 69) * 1e9 + offset_ns, abs=1e6)


def test_inlet_needs_both_band_streams_with_the_right_layout():
    prefix = unique_prefix()
    with pytest.raises(ConnectionError, match=f"{prefix}-upper"):
        LslInlet(prefix, resolve_timeout_s=0.3).connect()
    _upper = pylsl.StreamOutlet(stream_info(prefix, "upper", "t/u"))
    _forearm = pylsl.StreamOutlet(
        pylsl.StreamInfo(stream_name(prefix, "forearm"), "Quaternion", 9, 50.0)
    )
    with pytest.raises(ConnectionError, match="9 channels"):
        LslInlet(prefix, resolve_timeout_s=1.0).connect()
