"""Replays recorded forearm sEMG (the ``myo-readings`` layout) as the EMG source, in real time.

Input: a session folder (``<participant>-<session>/`` with ``0.txt`` and ``7.txt``, played in that
order, as recorded) or one such file. Lines are ``e1,...,e8,label`` (raw Myo counts, label 0 rest /
7 fist) at 200 Hz, with no time column: sample i is at i / 200 s. The emg service's loader
(``common.myo_readings``) reads them, so malformed lines are reported and skipped exactly as
there.

Delivery is like Myo notifications: frames of 2 consecutive samples, each stamped with the time of
its last sample (connect time + (2k + 1) x 5 ms) and delivered at that time. The labels are not
published (no bus message carries them; ``teleop emg evaluate`` reads them from the files).
Combine it with the band quaternion replay via ``devices.combined.CombinedDevice`` (ingest
``--source csv --imu A.csv --emg-csv SESSION``); both then start at the same instant.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from common.device import EmgChunk, Reading
from common.myo_readings import SAMPLE_RATE_HZ, load_file, load_session
from services.ingest.devices.replay import ScheduledReplay

#: Samples per delivered frame, as in a Myo EMG notification.
FRAME_SAMPLES = 2


def load_emg_recording(path: Path) -> np.ndarray:
    """(n, 8) int8 counts of a session folder (0.txt then 7.txt) or of one file;
    ValueError if unusable."""
    path = Path(path)
    try:
        if path.is_dir():
            emg = np.concatenate([segment.emg for segment in load_session(path).segments])
        else:
            emg = load_file(path)[0].emg
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from exc
    if not len(emg):
        raise ValueError(f"{path}: no valid EMG samples (expected lines e1,...,e8,label)")
    return emg.astype(np.int8)


class EmgCsvReplay(ScheduledReplay):
    """Delivers a recording's EMG frames when their time (from connect) comes."""

    name = "emg-csv"

    def __init__(self, path: Path, clock: Callable[[], int] = time.time_ns):
        super().__init__(clock)
        self.path = Path(path)
        self._emg = load_emg_recording(self.path)
        self._frames = -(-len(self._emg) // FRAME_SAMPLES)

    @property
    def duration_s(self) -> float:
        return len(self._emg) / SAMPLE_RATE_HZ

    def __len__(self) -> int:
        return self._frames

    def _offset_ns(self, k: int) -> int:
        last = min((k + 1) * FRAME_SAMPLES, len(self._emg)) - 1
        return int(round(last * 1e9 / SAMPLE_RATE_HZ))

    def _deliver(self, reading: Reading, k: int, ts_ns: int) -> None:
        rows = self._emg[k * FRAME_SAMPLES : (k + 1) * FRAME_SAMPLES]
        reading.emg.append(EmgChunk(ts_ns, rows, SAMPLE_RATE_HZ))
