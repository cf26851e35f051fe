"""What the fault bench sees of one session: every message it needs, with its receive time.

Zenoh threads append; scenarios read copies (``robot_states()`` etc.) between their actions.
Times: ``*_ts_ns`` are the messages' epoch stamps, ``recv_ns`` the bench's epoch clock when the
message arrived, liveliness events carry both the epoch and the monotonic clock.
"""

from __future__ import annotations

import bisect
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from common.bus import Bus
from common.impair import control_key
from schemas.keys import SessionKeys
from schemas.messages import (
    ArmIncrement,
    Command,
    CommandKind,
    GripState,
    OperatorTruth,
    RobotState,
    ServiceStats,
)


@dataclass(frozen=True)
class RobotSamples:
    """RobotState fields as arrays, in measured-time order."""

    t_ns: np.ndarray  # measured_ts_ns
    p_m: np.ndarray  # (n, 3) TCP position, Σ_MB
    status: np.ndarray  # RobotStatus values
    engaged: np.ndarray  # bool
    seq: np.ndarray  # restarts at 0 with each robot process
    source_ns: np.ndarray  # source_ts_ns: the operator sample behind the target in use (0: none)

    def select(self, keep: np.ndarray | slice) -> RobotSamples:
        return RobotSamples(
            self.t_ns[keep],
            self.p_m[keep],
            self.status[keep],
            self.engaged[keep],
            self.seq[keep],
            self.source_ns[keep],
        )

    def between(self, t0_ns: int, t1_ns: int) -> RobotSamples:
        """The states measured in [t0, t1]."""
        return self.select((self.t_ns >= t0_ns) & (self.t_ns <= t1_ns))

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True)
class LivelinessEvent:
    service: str
    alive: bool  # PUT (True) or DELETE (False)
    epoch_ns: int
    mono_ns: int


class FaultProbe:
    """Subscribes one session's truth, robot state, increments, commands, grip, stats and tokens."""

    def __init__(self, session: zenoh.Session, keys: SessionKeys):
        self.keys = keys
        self.session = session
        self.bus = Bus(session, "bench-faults")
        self._lock = threading.Lock()
        self._truth: list[tuple[int, tuple[float, float, float], bool]] = []
        self._newest_truth_ns = 0
        #: Longest delay between an operator sample's time and its arrival here [ns]: more than a
        #: few tens of ms means the machine cannot run the operator in real time.
        self.max_truth_lag_ns = 0
        self._lag_since_mark_ns = 0
        self._robot: list[tuple[int, tuple[float, float, float], int, bool, int, int]] = []
        self.increments: list[tuple[int, ArmIncrement]] = []
        self.commands: list[tuple[int, Command]] = []
        self.grips: list[tuple[int, bool]] = []
        self.stats: dict[str, list[tuple[int, ServiceStats]]] = {}
        self.liveliness: list[LivelinessEvent] = []
        self._events = threading.Condition(self._lock)
        bus = self.bus
        bus.subscribe(keys.operator_truth, OperatorTruth, self._on_truth)
        bus.subscribe(keys.robot_state, RobotState, self._on_state)
        bus.subscribe(
            keys.arm_increment, ArmIncrement, lambda m, _k: self._append(self.increments, m)
        )
        bus.subscribe(keys.command, Command, lambda m, _k: self._append(self.commands, m))
        bus.subscribe(keys.grip, GripState, lambda m, _k: self._append(self.grips, m.closed))
        bus.subscribe(keys.stats_all, ServiceStats, self._on_stats)
        self._liveliness_sub = session.liveliness().declare_subscriber(
            keys.alive_all, self._on_token
        )
        self._cmd_pub = bus.publisher(keys.command, block=True)  # never dropped for congestion
        self._cmd_seq = 0

    # -- zenoh threads -------------------------------------------------------------------------
    def _append(self, target: list, item) -> None:
        with self._lock:
            target.append((time.time_ns(), item))

    def _on_truth(self, m: OperatorTruth, _k: str) -> None:
        with self._lock:
            self._truth.append((m.source_ts_ns, m.wrist_position_m, m.grip_intent))
            self._newest_truth_ns = max(self._newest_truth_ns, m.source_ts_ns)
            lag = time.time_ns() - m.source_ts_ns
            self.max_truth_lag_ns = max(self.max_truth_lag_ns, lag)
            self._lag_since_mark_ns = max(self._lag_since_mark_ns, lag)

    def _on_state(self, m: RobotState, _k: str) -> None:
        with self._lock:
            # Kept in measured-time order (arrivals are, almost always)
            # for the bisection in robot().
            row = (
                m.measured_ts_ns,
                m.ee_position_m,
                int(m.status),
                m.engaged,
                m.seq,
                m.source_ts_ns,
            )
            if self._robot and row[0] < self._robot[-1][0]:
                bisect.insort(self._robot, row, key=lambda r: r[0])
            else:
                self._robot.append(row)

    def _on_stats(self, m: ServiceStats, _k: str) -> None:
        with self._lock:
            self.stats.setdefault(m.service, []).append((time.time_ns(), m))

    def _on_token(self, sample: zenoh.Sample) -> None:
        event = LivelinessEvent(
            str(sample.key_expr).rsplit("/", 1)[-1],
            sample.kind == zenoh.SampleKind.PUT,
            time.time_ns(),
            time.monotonic_ns(),
        )
        with self._events:
            self.liveliness.append(event)
            self._events.notify_all()

    # -- the bench's own messages --------------------------------------------------------------
    def command(self, kind: CommandKind, source_ts_ns: int = 0) -> None:
        """Send a clutch command as the operator would (issuer ``bench-faults``), stamped with the
        operator's time ``source_ts_ns`` (default: now): sync engages from the first increment
        sampled at or after a command's source time."""
        self._cmd_pub.put(
            Command(
                session=self.keys.session,
                seq=self._cmd_seq,
                source_ts_ns=source_ts_ns or time.time_ns(),
                kind=kind,
                issuer="bench-faults",
            )
        )
        self._cmd_seq += 1

    def impair(self, spec: str) -> None:
        """New impairment for every process started with ``control=1`` ('' = none)."""
        self.session.put(control_key(self.keys.session), spec.encode())

    # -- reading -------------------------------------------------------------------------------
    def wait_liveliness(
        self, service: str, alive: bool, after_mono_ns: int, timeout_s: float
    ) -> LivelinessEvent | None:
        """The first token event of ``service`` of that kind after a monotonic time, or None."""
        deadline = time.monotonic() + timeout_s
        with self._events:
            while True:
                for e in self.liveliness:
                    if e.service == service and e.alive is alive and e.mono_ns >= after_mono_ns:
                        return e
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._events.wait(remaining)

    def first_truth_ns(self, timeout_s: float = 60.0) -> int:
        """Source time of the operator's first sample: the start of its script."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if self._truth:
                    return min(r[0] for r in self._truth[:50])
            time.sleep(0.05)
        raise TimeoutError(f"no operator truth within {timeout_s:.0f} s")

    def take_lag_ms(self) -> float:
        """The longest operator-sample delay since the previous call [ms]."""
        with self._lock:
            lag, self._lag_since_mark_ns = self._lag_since_mark_ns, 0
        return lag / 1e6

    @property
    def newest_truth_ns(self) -> int:
        """Source time of the newest operator sample received: how far the operator has got."""
        with self._lock:
            return self._newest_truth_ns

    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            rows = list(self._truth)
        t = np.array([r[0] for r in rows], dtype=np.int64)
        order = np.argsort(t, kind="stable")
        return t[order], np.array([r[1] for r in rows], dtype=float).reshape(-1, 3)[order]

    def grip_intent_between(self, t0_ns: int, t1_ns: int) -> bool:
        """Whether the operator meant to squeeze at any moment of [t0, t1]."""
        with self._lock:
            return any(r[2] for r in self._truth if t0_ns <= r[0] <= t1_ns)

    def grips_between(self, t0_ns: int, t1_ns: int) -> list[bool]:
        """GripState.closed of the decisions received in [t0, t1]."""
        with self._lock:
            return [closed for recv, closed in self.grips if t0_ns <= recv <= t1_ns]

    def robot(self, since_ns: int | None = None) -> RobotSamples:
        """The robot states received, or only those measured at or after ``since_ns`` (cheap:
        scenarios poll recent states every few milliseconds, the whole run holds 100 per second)."""
        with self._lock:
            start = (
                0
                if since_ns is None
                else bisect.bisect_left(self._robot, since_ns, key=lambda r: r[0])
            )
            rows = self._robot[start:]
        return RobotSamples(
            np.array([r[0] for r in rows], dtype=np.int64),
            np.array([r[1] for r in rows], dtype=float).reshape(-1, 3),
            np.array([r[2] for r in rows], dtype=int),
            np.array([r[3] for r in rows], dtype=bool),
            np.array([r[4] for r in rows], dtype=np.int64),
            np.array([r[5] for r in rows], dtype=np.int64),
        )

    def newest_robot_source_ns(self) -> int:
        """Source time of the newest operator sample an engaged robot state derives from
        (0: none)."""
        with self._lock:
            return max((r[5] for r in self._robot[-50:] if r[3]), default=0)

    def latest_stats(self, service: str) -> ServiceStats | None:
        with self._lock:
            history = self.stats.get(service)
            return history[-1][1] if history else None

    def counters(self, service: str) -> dict[str, int]:
        stats = self.latest_stats(service)
        return dict(stats.counters) if stats else {}

    def wait_stats_after(self, epoch_ns: int, services: list[str], timeout_s: float = 5.0) -> bool:
        """Block until each service has published stats after ``epoch_ns``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if all(self.stats.get(s) and self.stats[s][-1][0] > epoch_ns for s in services):
                    return True
            time.sleep(0.1)
        return False
