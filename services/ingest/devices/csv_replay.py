"""Replays recorded band quaternions from a CSV file with their original timing.

Format: header ``t_s,qu_w,qu_x,qu_y,qu_z,qf_w,qf_x,qf_y,qf_z``, one row per instant: time [s] and
the upper-arm and forearm quaternions (w, x, y, z, each band w.r.t. its own inertial frame). Times
must increase strictly. Row i is stamped and delivered at connect time + (t_i - t_0); both bands'
samples of a row share that timestamp.

The whole file is checked when the device is created, so a bad header, a truncated or
non-numeric line, or a quaternion that is not of unit norm fails at once, naming the line.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from common.csv_table import CsvFormatError, read_time_table
from common.device import BandSample, Reading
from schemas.messages import QUATERNION_NORM_TOLERANCE, Band
from services.ingest.devices.replay import ScheduledReplay

HEADER = ["t_s", "qu_w", "qu_x", "qu_y", "qu_z", "qf_w", "qf_x", "qf_y", "qf_z"]


def load_quaternion_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s (n,), q_upper (n, 4), q_forearm (n, 4)), quaternions normalised."""
    data = read_time_table(path, HEADER)
    for name, cols in (("qu", slice(1, 5)), ("qf", slice(5, 9))):
        norms = np.linalg.norm(data[:, cols], axis=1)
        bad = np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE)
        if bad.size:
            raise CsvFormatError(
                f"{path}: data row {bad[0] + 1}: {name} has norm {norms[bad[0]]:.4f}, not 1"
            )
    q_u = data[:, 1:5] / np.linalg.norm(data[:, 1:5], axis=1, keepdims=True)
    q_f = data[:, 5:9] / np.linalg.norm(data[:, 5:9], axis=1, keepdims=True)
    return data[:, 0], q_u, q_f


class CsvReplay(ScheduledReplay):
    """Delivers each row's two band samples when its time (relative to the first row) comes."""

    name = "csv"

    def __init__(self, path: Path, clock: Callable[[], int] = time.time_ns):
        super().__init__(clock)
        self.path = Path(path)
        self._t_s, self._q_u, self._q_f = load_quaternion_csv(self.path)

    def __len__(self) -> int:
        return len(self._t_s)

    def _offset_ns(self, i: int) -> int:
        return int(round((self._t_s[i] - self._t_s[0]) * 1e9))

    def _deliver(self, reading: Reading, i: int, ts_ns: int) -> None:
        reading.imu.append(BandSample(Band.UPPER, ts_ns, self._q_u[i]))
        reading.imu.append(BandSample(Band.FOREARM, ts_ns, self._q_f[i]))
