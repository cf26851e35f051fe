"""The latency bench's probe on one session's bus: when each hop published each source sample
(the hops are listed in :mod:`teleop.bench.latency`).
"""

from __future__ import annotations

import threading

import numpy as np

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import (
    ArmIncrement,
    EmgFrame,
    GripState,
    ImuSample,
    LoopStats,
    RobotState,
    RobotTarget,
    ServiceStats,
)
from schemas.topics import OWN_NAME
from services.kinematics import DEFAULT_PAIR_WAIT_S
from teleop.bench.loop_reports import (
    reports_within,
    second_within,
    summarise_loop,
    summarise_timing,
    with_baseline,
)

#: The kinematics' default --pair-wait-s [ns]: how far the forearm stream may run ahead of a
#: forearm sample before it is paired without a newer upper-arm sample.
PAIR_WAIT_NS = int(DEFAULT_PAIR_WAIT_S * 1e9)


class LatencyProbe:
    """Collects the timestamps of one session's messages (zenoh threads; cheap handlers)."""

    def __init__(self, bus: Bus, keys: SessionKeys):
        self._lock = threading.Lock()
        self.imu_publish: dict[int, int] = {}
        self.upper_publish: dict[int, int] = {}
        self.imu_source_to_host: list[int] = []
        self.increment_publish: dict[int, int] = {}
        self.target_first_publish: dict[int, int] = {}
        self.applied: dict[int, int] = {}
        self.emg_publish: dict[
            int, int
        ] = {}  # EmgFrame source time (its newest sample) → publish time
        self.grip_publish: dict[int, int] = {}
        self.grip_flips: list[tuple[int, bool]] = []
        self.target_grip: list[tuple[int, bool]] = []
        self.stats: dict[str, list[ServiceStats]] = {}
        self._last_grip: bool | None = None
        self._last_target_grip: bool | None = None
        self._first_engaged_ns: int | None = (
            None  # publish times of the first and last engaged target
        )
        self._last_engaged_ns: int | None = None
        bus.subscribe_registered(
            keys,
            "bench",
            {
                "imu/forearm": self._on_imu,
                "imu/upper": self._on_upper,
                "arm/increment": self._on_increment,
                "robot/target": self._on_target,
                "robot/state": self._on_state,
                "grip": self._on_grip,
                "emg/raw": self._on_emg,
                f"stats/{OWN_NAME}": self._on_stats,
            },
        )

    def _on_imu(self, m: ImuSample, _k: str) -> None:
        with self._lock:
            self.imu_publish[m.source_ts_ns] = m.publish_ts_ns
            self.imu_source_to_host.append(m.publish_ts_ns - m.source_ts_ns)

    def _on_upper(self, m: ImuSample, _k: str) -> None:
        with self._lock:
            self.upper_publish.setdefault(m.source_ts_ns, m.publish_ts_ns)

    def _on_increment(self, m: ArmIncrement, _k: str) -> None:
        with self._lock:
            self.increment_publish.setdefault(m.source_ts_ns, m.publish_ts_ns)

    def _on_target(self, m: RobotTarget, _k: str) -> None:
        with self._lock:
            self.target_first_publish.setdefault(m.source_ts_ns, m.publish_ts_ns)
            if m.engaged:
                if self._first_engaged_ns is None:
                    self._first_engaged_ns = m.publish_ts_ns
                self._last_engaged_ns = m.publish_ts_ns
            if m.gripper_closed != self._last_target_grip:
                self.target_grip.append((m.publish_ts_ns, m.gripper_closed))
                self._last_target_grip = m.gripper_closed

    def _on_state(self, m: RobotState, _k: str) -> None:
        if m.source_applied_ts_ns:
            with self._lock:
                self.applied.setdefault(m.source_ts_ns, m.source_applied_ts_ns)

    def _on_emg(self, m: EmgFrame, _k: str) -> None:
        with self._lock:
            self.emg_publish.setdefault(m.source_ts_ns, m.publish_ts_ns)

    def _on_grip(self, m: GripState, _k: str) -> None:
        with self._lock:
            self.grip_publish.setdefault(m.source_ts_ns, m.publish_ts_ns)
            # The first decision is no flip: the targets may have carried that state all along, and
            # it would pair with their next change to it, a whole squeeze later.
            if self._last_grip is not None and m.closed != self._last_grip:
                self.grip_flips.append((m.publish_ts_ns, m.closed))
            self._last_grip = m.closed

    def _on_stats(self, m: ServiceStats, _k: str) -> None:
        with self._lock:
            self.stats.setdefault(m.service, []).append(m)

    # -- summaries ----------------------------------------------------------------------------
    def hops_ns(self) -> dict[str, np.ndarray]:
        with self._lock:
            imu, upper, inc, tgt, app = (
                dict(self.imu_publish),
                dict(self.upper_publish),
                dict(self.increment_publish),
                dict(self.target_first_publish),
                dict(self.applied),
            )
            flips, tgrip = list(self.grip_flips), list(self.target_grip)
            emg_frames, grips = dict(self.emg_publish), dict(self.grip_publish)
            s2h = np.array(self.imu_source_to_host, dtype=float)

        def pairs(a: dict[int, int], b: dict[int, int]) -> np.ndarray:
            common = a.keys() & b.keys()
            return np.array([b[k] - a[k] for k in common], dtype=float)

        ready = pair_ready_ns(imu, upper)
        emg = []
        for t_flip, closed in flips:
            later = [t for t, c in tgrip if t >= t_flip and c == closed]
            if later:
                emg.append(min(later) - t_flip)
        return {
            "sensor_to_host": s2h,
            "ingest_to_kinematics": pairs(imu, inc),
            "pairing_wait": pairs(imu, ready),
            "kinematics": pairs(ready, inc),
            "kinematics_to_sync": pairs(inc, tgt),
            "sync_to_robot": pairs(tgt, app),
            "ingest_to_emg": pairs(emg_frames, grips),
            "emg_to_robot": np.array(emg, dtype=float),
            "e2e": pairs(ready, app),
            "e2e_from_forearm": pairs(imu, app),
        }

    def judged_span_ns(self) -> tuple[int, int] | None:
        """While the robot followed the operator [epoch ns]: from the first engaged target to the
        last one, or to the operator's last forearm sample if that came earlier (the sync holds
        the last target after it). None if the robot never followed."""
        with self._lock:
            first, last = self._first_engaged_ns, self._last_engaged_ns
            last_sample = max(self.imu_publish.values(), default=None)
        if first is None or last_sample is None:
            return None
        return first, min(last, last_sample)

    def reports(self, service: str, judged: bool = True) -> list[ServiceStats]:
        """A service's ~1 s reports; ``judged``: only those of seconds wholly within
        :meth:`judged_span_ns` (:func:`reports_within`)."""
        with self._lock:
            reports = list(self.stats.get(service, []))
        return reports_within(reports, self.judged_span_ns()) if judged else reports

    def loop_seconds(
        self, service: str, loop: str, judged: bool = True
    ) -> list[tuple[int, LoopStats]]:
        """A loop's :meth:`reports` with their publish times [epoch ns]."""
        return [
            (s.publish_ts_ns, s.loops[loop])
            for s in self.reports(service, judged)
            if loop in s.loops
        ]

    def loops(self, service: str, loop: str) -> dict[str, float]:
        """Rate, worst p99 jitter and overruns of a loop over the judged seconds
        (from ServiceStats)."""
        span = self.judged_span_ns()
        return summarise_loop(
            with_baseline(
                self.loop_seconds(service, loop, judged=False), lambda t: second_within(t, span)
            )
        )

    def loop_span_ns(self, service: str, loop: str) -> tuple[int, int] | None:
        """Publish times [epoch ns] of a loop's first and last judged report
        (the seconds :meth:`loops` summarises)."""
        times = [t for t, _ in self.loop_seconds(service, loop)]
        return (times[0], times[-1]) if times else None

    def timing(self, service: str, name: str) -> dict[str, float]:
        """:func:`summarise_timing` of a service's timing ``name`` over its :meth:`reports`."""
        return summarise_timing(self.reports(service), name)


def pair_ready_ns(forearm: dict[int, int], upper: dict[int, int]) -> dict[int, int]:
    """Per forearm source time: when the host had what pairing needs [publish time, ns].

    That is the forearm sample itself and either an upper-arm sample at or after its source time
    or a forearm sample ``PAIR_WAIT_NS`` or more after it (then the pairer stops waiting).
    """

    def earliest_from(published: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
        src = np.array(sorted(published), dtype=np.int64)
        pub = np.array([published[k] for k in src.tolist()], dtype=np.int64)
        # suffix minimum: the earliest publish among samples with source time >= src[i]
        return src, np.minimum.accumulate(pub[::-1])[::-1] if pub.size else pub

    up_src, up_first = earliest_from(upper)
    fa_src, fa_first = earliest_from(forearm)
    never = np.iinfo(np.int64).max
    out = {}
    for ts, published in forearm.items():
        i = int(np.searchsorted(up_src, ts))
        j = int(np.searchsorted(fa_src, ts + PAIR_WAIT_NS))
        release = min(
            int(up_first[i]) if i < up_src.size else never,
            int(fa_first[j]) if j < fa_src.size else never,
        )
        if release != never:
            out[ts] = max(published, release)
    return out
