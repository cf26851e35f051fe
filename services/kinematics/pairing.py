"""Pairing the upper-arm and forearm IMU streams in source time.

The two bands sample at 50 Hz each on their own clocks (with their own phase), and Bluetooth
delivers their samples late, unevenly, sometimes two at once, sometimes not at all. Eq. (2)
needs both orientations at the same instant, so each forearm sample is paired with the upper-arm
orientation *interpolated (slerp) to the forearm sample's source time*:

- bracketed by two upper-arm samples (each within ``max_gap_s``): slerp between them;
- newer than every upper-arm sample so far: wait for the next upper-arm sample, but only while the
  forearm stream is less than ``max_wait_s`` ahead (in source time) of the waiting sample; then hold
  the newest upper-arm sample (zero-order hold). ``max_wait_s = 0`` never waits (lowest latency,
  up to one period of upper-arm motion as error); the default of one IMU period (0.02 s) waits at
  most until the next forearm sample arrives;
- otherwise the nearest upper-arm sample within ``max_gap_s``; none: dropped as unpaired.

Why interpolate rather than take the nearest sample: with the bands half a period out of phase
the nearest upper-arm sample is up to 10 ms away, which at 0.4 rad/s of shoulder motion is 1.2 mm
at the elbow; the slerp error is second order in the period.

Samples older than the newest of their band are dropped as stale, equal timestamps as
duplicates. Timestamps are integer epoch nanoseconds; quaternions (w, x, y, z).
"""

from __future__ import annotations

import bisect
from collections import Counter
from dataclasses import dataclass

import numpy as np

from common.quaternion import normalize

#: Upper-arm history kept for interpolation [s]; several periods of the worst Bluetooth delay.
HISTORY_S = 0.5


def slerp(q0, q1, fraction: float) -> np.ndarray:
    """Spherical linear interpolation from q0 (fraction 0) to q1 (1), the short way round.

    numpy instead of scipy's ``Slerp``: this runs for every IMU sample, and building scipy
    ``Rotation`` objects costs about 100 µs a call here (tests compare the two).
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:  # q and -q are the same rotation: take the nearer one
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly equal: linear interpolation is exact to rounding
        return normalize(q0 + fraction * (q1 - q0))
    theta = np.arccos(dot)
    return (np.sin((1.0 - fraction) * theta) * q0 + np.sin(fraction * theta) * q1) / np.sin(theta)


@dataclass(frozen=True)
class ImuPair:
    """Both band orientations (as measured, Σ_I of each band) at one forearm sample time."""

    source_ts_ns: int
    q_upper: np.ndarray
    q_forearm: np.ndarray


#: Default longest wait for a forearm sample's upper-arm sample, in source time [s].
DEFAULT_PAIR_WAIT_S = 0.02


class ImuPairer:
    """Pairs each forearm sample with the upper-arm orientation at its source time."""

    def __init__(self, max_wait_s: float = DEFAULT_PAIR_WAIT_S, max_gap_s: float = 0.1):
        if max_wait_s < 0 or max_gap_s <= 0:
            raise ValueError("max_wait_s must be >= 0 and max_gap_s > 0")
        self.max_wait_ns = int(max_wait_s * 1e9)
        self.max_gap_ns = int(max_gap_s * 1e9)
        self._upper_ts: list[int] = []
        self._upper_q: list[np.ndarray] = []
        self._pending: list[
            tuple[int, np.ndarray]
        ] = []  # forearm samples waiting for the upper arm
        self._last_forearm_ts: int | None = None
        self.counts: Counter[str] = Counter()

    def add_upper(self, ts_ns: int, q) -> list[ImuPair]:
        if self._upper_ts and ts_ns <= self._upper_ts[-1]:
            self._count_old("upper", ts_ns, self._upper_ts[-1])
            return []
        self._upper_ts.append(ts_ns)
        self._upper_q.append(np.asarray(q, dtype=float))
        cut = bisect.bisect_left(self._upper_ts, ts_ns - int(HISTORY_S * 1e9))
        if cut:
            del self._upper_ts[:cut], self._upper_q[:cut]
        return self._resolve()

    def add_forearm(self, ts_ns: int, q) -> list[ImuPair]:
        if self._last_forearm_ts is not None and ts_ns <= self._last_forearm_ts:
            self._count_old("forearm", ts_ns, self._last_forearm_ts)
            return []
        self._last_forearm_ts = ts_ns
        self._pending.append((ts_ns, np.asarray(q, dtype=float)))
        return self._resolve()

    def _count_old(self, band: str, ts_ns: int, newest_ns: int) -> None:
        self.counts[
            f"dropped_duplicate_{band}" if ts_ns == newest_ns else f"dropped_stale_{band}"
        ] += 1

    def _resolve(self) -> list[ImuPair]:
        out: list[ImuPair] = []
        while self._pending:
            ts, q_f = self._pending[0]
            newer_upper = bisect.bisect_left(self._upper_ts, ts)
            if newer_upper == len(self._upper_ts) and self._last_forearm_ts - ts < self.max_wait_ns:
                break  # the upper arm may still deliver a sample at or after ts: wait
            self._pending.pop(0)
            q_u = self._upper_at(ts, newer_upper)
            if q_u is None:
                self.counts["dropped_unpaired"] += 1
            else:
                out.append(ImuPair(ts, q_u, q_f))
        return out

    def _upper_at(self, ts: int, i: int) -> np.ndarray | None:
        """Upper-arm orientation at ``ts``; ``i`` = index
        of the first upper sample at or after it."""
        n = len(self._upper_ts)
        if i < n and self._upper_ts[i] == ts:
            self.counts["paired_exact"] += 1
            return self._upper_q[i]
        before_ok = i > 0 and ts - self._upper_ts[i - 1] <= self.max_gap_ns
        after_ok = i < n and self._upper_ts[i] - ts <= self.max_gap_ns
        if before_ok and after_ok:
            self.counts["paired_interpolated"] += 1
            t0, t1 = self._upper_ts[i - 1], self._upper_ts[i]
            return slerp(self._upper_q[i - 1], self._upper_q[i], (ts - t0) / (t1 - t0))
        if before_ok or after_ok:
            self.counts["paired_held"] += 1
            return self._upper_q[i - 1] if before_ok else self._upper_q[i]
        return None
