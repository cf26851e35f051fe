"""The sensor model produces the statistics its profile states; EMG follows the grip; CSV replay."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.csv_table import CsvFormatError
from common.quaternion import IDENTITY
from schemas.messages import Band
from services.ingest.devices.csv_replay import CsvReplay
from sim.emg_synth import EmgSynth
from sim.profile import PROFILES, get_profile
from sim.sensor_model import BandImu, BluetoothLink, Tremor

PAPER = PROFILES["paper"]
MS = 1_000_000


def test_band_imu_offset_noise_and_drift_statistics():
    n = 3000
    t = np.arange(n) / 50.0  # one minute at 50 Hz
    offsets, noise_deg, drift_deg = [], [], []
    for seed in range(8):
        imu = BandImu(PAPER, np.random.default_rng(seed))
        offsets.append(imu.yaw_offset_deg)
        measured = Rotation.from_quat(imu.measure(t, np.tile(IDENTITY, (n, 1))), scalar_first=True)
        # Remove the heading model (offset + drift) to leave the noise, in the band frame.
        heading = imu.yaw_offset_deg + imu.drift_rate_deg_per_s * t
        residual = (
            Rotation.from_euler("z", heading[:, None], degrees=True).inv() * measured
        ).as_rotvec(degrees=True)
        noise_deg.append(residual[:, :2])  # x, y: free of the heading random walk
        drift_deg.append(abs(imu.drift_rate_deg_per_s) * 60)
    assert all(abs(o) <= PAPER.max_yaw_offset_deg for o in offsets) and np.std(offsets) > 5
    assert np.std(np.concatenate(noise_deg)) == pytest.approx(PAPER.orientation_noise_deg, rel=0.05)
    assert drift_deg == pytest.approx([PAPER.yaw_drift_deg_per_min] * 8)


def test_ideal_band_is_exact():
    imu = BandImu(PROFILES["ideal"], np.random.default_rng(0))
    q = Rotation.random(20, random_state=1).as_quat(scalar_first=True)
    np.testing.assert_allclose(
        np.abs(np.sum(imu.measure(np.arange(20) / 50, q) * q, axis=1)), 1.0, atol=1e-15
    )


def test_bluetooth_link_delay_bunching_and_loss():
    link = BluetoothLink(PAPER, np.random.default_rng(0))
    n = 20000
    delivered = []
    for k in range(n):
        source = k * 20 * MS
        delivered += [(d, source_of) for d, source_of in link.send(source, source)]
    delivery = np.array([d for d, _ in delivered])
    source = np.array([s for _, s in delivered])
    delay_ms = (delivery - source) / MS
    assert np.all(np.diff(delivery) >= 0)  # in order
    assert delay_ms.min() >= PAPER.base_latency_ms
    assert (
        delay_ms.max() <= PAPER.base_latency_ms + PAPER.jitter_max_ms + 20 * 3
    )  # bunching adds periods
    assert np.median(delay_ms) == pytest.approx(
        PAPER.base_latency_ms + PAPER.jitter_mean_ms * np.log(2), abs=1.5
    )
    loss = 1 - len(delivered) / n
    assert abs(loss - PAPER.loss_probability) < 4 * np.sqrt(PAPER.loss_probability / n)
    assert link.lost == n - len(delivered)
    assert link.bunched / n == pytest.approx(PAPER.bunch_probability, abs=0.005)
    # Delivered together: the bunched ones, and those a long delay made catch up with the next.
    assert np.sum(np.diff(delivery) == 0) >= link.bunched


def test_ideal_link_delivers_at_the_sampling_time():
    link = BluetoothLink(PROFILES["ideal"], np.random.default_rng(0))
    assert [link.send(k * 20 * MS, k) for k in range(3)] == [
        [(0, 0)],
        [(20 * MS, 1)],
        [(40 * MS, 2)],
    ]


def test_tremor_amplitude_and_frequency():
    tremor = Tremor(PAPER, np.random.default_rng(3), reach_m=0.55)
    t = np.arange(0, 60, 0.002)
    wrist = tremor.rotation(t).apply([0.55, 0.0, 0.0])
    displacement = wrist - [0.55, 0.0, 0.0]
    rms_mm = np.sqrt(np.mean(displacement[:, 1:] ** 2, axis=0)) * 1e3
    assert rms_mm == pytest.approx([PAPER.tremor_rms_mm] * 2, rel=0.3)
    assert np.abs(displacement).max() * 1e3 < 1.5  # about a millimetre at most
    spectrum = np.abs(np.fft.rfft(displacement[:, 1]))
    freqs = np.fft.rfftfreq(len(t), 0.002)
    in_band = (freqs >= 8) & (freqs <= 12)
    assert (spectrum[in_band] ** 2).sum() > 0.99 * (spectrum**2).sum()


def test_unknown_profile_is_refused():
    with pytest.raises(ValueError, match="ideal"):
        get_profile("noisy")


def test_emg_follows_the_grip_intent():
    synth = EmgSynth(np.random.default_rng(0))
    intent = np.zeros(1200, dtype=bool)
    intent[400:800] = True  # 2 s rest, 2 s fist, 2 s rest at 200 Hz
    chunks = [
        synth.generate(intent[i : i + 2]) for i in range(0, 1200, 2)
    ]  # as the device does: 2 per frame
    emg = np.concatenate(chunks)
    assert emg.dtype == np.int8 and emg.shape == (1200, 8)
    rest = np.abs(emg[50:380].astype(float)).mean()
    fist = np.abs(emg[450:780].astype(float)).mean(axis=0)
    assert rest < 3 and np.all(fist > 5 * rest)
    assert fist.max() / fist.min() > 1.3  # per-channel gains differ
    # Onset takes about 0.1 s: 10 ms after the squeeze starts the activity is still small.
    assert np.abs(emg[402:404].astype(float)).mean() < np.abs(emg[430:470].astype(float)).mean() / 3
    # Chunking does not change the signal.
    whole = EmgSynth(np.random.default_rng(0)).generate(intent)
    np.testing.assert_array_equal(whole, emg)


QUAT_HEADER = "t_s,qu_w,qu_x,qu_y,qu_z,qf_w,qf_x,qf_y,qf_z\n"


def test_csv_replay_keeps_the_original_timing(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text(
        QUAT_HEADER + "10.00,1,0,0,0,1,0,0,0\n10.02,1,0,0,0,0,1,0,0\n10.05,1,0,0,0,1,0,0,0\n"
    )
    clock = [1_000 * MS]
    device = CsvReplay(path, clock=lambda: clock[0])
    device.connect()
    seen = []
    while not device.finished:
        clock[0] = device.next_due_ns()
        seen += [(clock[0], s.band, s.source_ts_ns) for s in device.read().imu]
    assert [(w - 1_000 * MS, b, ts - 1_000 * MS) for w, b, ts in seen] == [
        (0, Band.UPPER, 0),
        (0, Band.FOREARM, 0),
        (20 * MS, Band.UPPER, 20 * MS),
        (20 * MS, Band.FOREARM, 20 * MS),
        (50 * MS, Band.UPPER, 50 * MS),
        (50 * MS, Band.FOREARM, 50 * MS),
    ]


@pytest.mark.parametrize(
    "text, message",
    [
        ("t,qu_w\n", "header"),
        (QUAT_HEADER + "0,1,0,0,0,1,0,0,0\n0.02,1,0,0,0,1,0\n", "line 3: expected 9 fields"),
        (QUAT_HEADER + "0,1,0,0,0,1,0,0,0\n0.02,1,0,0,0,1,0,0,0", "truncated"),
        (QUAT_HEADER + "0,1,0,0,0,1,0,0,0\n0.02,1,0,0,0,1,x,0,0\n", "line 3"),
        (QUAT_HEADER + "0,1,0,0,0,1,0,0,0\n0,1,0,0,0,1,0,0,0\n", "must increase"),
        (QUAT_HEADER + "0,1,0,0,0,0.5,0,0,0\n", "norm"),
        (QUAT_HEADER, "no rows"),
    ],
)
def test_csv_replay_refuses_bad_files(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(CsvFormatError, match=message):
        CsvReplay(path)
