"""Recorded EMG (myo-readings layout) as a source, alone or with the quaternion replay; the
device wiring."""

from __future__ import annotations

import numpy as np
import pytest

from common.myo_readings import load_session
from services.ingest.devices.combined import CombinedDevice
from services.ingest.devices.csv_replay import CsvReplay
from services.ingest.devices.emg_csv import EmgCsvReplay
from services.ingest.devices.lsl import LslInlet
from services.ingest.devices.myo import MyoDevice
from services.ingest.node import make_device
from tests.emg_data import session_dir

MS = 1_000_000


class Clock:
    def __init__(self, t_ns: int = 10**18):
        self.t_ns = t_ns

    def __call__(self) -> int:
        return self.t_ns


def drain(device, clock: Clock, step_ns: int, until_ns: int):
    frames = []
    while clock.t_ns < until_ns:
        clock.t_ns += step_ns
        frames += device.read().emg
    return frames


def test_replays_a_real_session_in_myo_frames_at_200_hz():
    folder = session_dir("10000-1")
    expected = np.concatenate([s.emg for s in load_session(folder).segments])
    clock = Clock()
    device = EmgCsvReplay(folder, clock=clock)
    device.connect()
    t0 = clock.t_ns
    assert device.next_due_ns() == t0 + 5 * MS  # the first frame's last sample
    frames = drain(device, clock, 7 * MS, t0 + int(device.duration_s * 1e9) + 20 * MS)
    assert device.finished and device.next_due_ns() is None
    assert all(f.samples.shape == (2, 8) and f.sample_rate_hz == 200.0 for f in frames[:-1])
    np.testing.assert_array_equal(
        np.concatenate([f.samples for f in frames]), expected
    )  # 0.txt then 7.txt
    stamps = np.array([f.source_ts_ns for f in frames[:3]]) - t0
    np.testing.assert_array_equal(stamps, [5 * MS, 15 * MS, 25 * MS])


def test_a_single_file_with_malformed_lines_skips_them_like_the_emg_loader(tmp_path):
    good = [
        ",".join(str((i * 7 + c) % 50 - 25) for c in range(8)) + f",{7 if i > 4 else 0}"
        for i in range(9)
    ]
    path = tmp_path / "7.txt"
    path.write_text("\n".join(good[:3] + ["1,2,3"] + good[3:] + ["1,2,3,4,5,6,7,999,0"]) + "\n")
    clock = Clock()
    device = EmgCsvReplay(path, clock=clock)
    device.connect()
    frames = drain(device, clock, 50 * MS, clock.t_ns + 100 * MS)
    counts = np.concatenate([f.samples for f in frames])
    assert (
        counts.shape == (9, 8) and [len(f.samples) for f in frames][-1] == 1
    )  # odd count: last frame of 1
    np.testing.assert_array_equal(counts[3], [int(v) for v in good[3].split(",")[:8]])
    with pytest.raises(ValueError, match="cannot read"):
        EmgCsvReplay(tmp_path / "missing.txt")


def test_combined_with_the_quaternion_replay(tmp_path):
    imu_csv = tmp_path / "bands.csv"
    imu_csv.write_text(
        "t_s,qu_w,qu_x,qu_y,qu_z,qf_w,qf_x,qf_y,qf_z\n"
        + "".join(f"{k * 0.02:.2f},1,0,0,0,1,0,0,0\n" for k in range(5))
    )
    emg_txt = tmp_path / "0.txt"
    emg_txt.write_text("".join("1,2,3,4,5,6,7,8,0\n" for _ in range(60)))  # 0.3 s
    clock = Clock()
    device = CombinedDevice([CsvReplay(imu_csv, clock=clock), EmgCsvReplay(emg_txt, clock=clock)])
    assert device.name == "csv+emg-csv"
    device.connect()
    t0 = clock.t_ns
    assert device.next_due_ns() == t0  # the first quaternion row
    imu, emg = [], []
    while not device.finished:
        clock.t_ns += 10 * MS
        reading = device.read()
        imu += reading.imu
        emg += reading.emg
    assert len(imu) == 10 and sum(len(f.samples) for f in emg) == 60
    assert clock.t_ns >= t0 + 295 * MS  # finished only once the longer recording is through


def test_make_device_wires_every_source(tmp_path):
    emg_txt = tmp_path / "0.txt"
    emg_txt.write_text("1,2,3,4,5,6,7,8,0\n")
    assert isinstance(make_device("csv", imu=None, emg_csv=emg_txt), EmgCsvReplay)
    with pytest.raises(ValueError, match="--imu FILE.csv and/or --emg-csv"):
        make_device("csv", imu=None)
    myo = make_device(
        "myo", imu=None, upper_address="AA:00:00:00:00:01", forearm_address="AA:00:00:00:00:02"
    )
    assert isinstance(myo, MyoDevice)
    with pytest.raises(ValueError, match="--upper-address"):
        make_device("myo", imu=None)
    lsl = make_device("lsl", imu=None, lsl_prefix="bench")
    assert isinstance(lsl, LslInlet) and lsl.prefix == "bench"
    with pytest.raises(ValueError, match="myo, lsl, csv"):
        make_device("bluetooth", imu=None)
