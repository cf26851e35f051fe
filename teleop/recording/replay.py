"""Put a recording's messages on the bus again with their original timing
(retimed, or into another session)."""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import zenoh

from common.rate import request_realtime
from schemas.keys import ROOT, split_key
from teleop.recording.read import RecordedMessage


def retarget(key: str, session: str | None) -> str:
    """The same key under another session id (replay into a fresh session)."""
    if session is None:
        return key
    _, suffix = split_key(key)
    return f"{ROOT}/{session}/{suffix}"


@dataclass(frozen=True)
class ReplayClock:
    """The replay's time as a function of the recording's: the first replayed message's publish
    time becomes ``epoch_start_ns`` and the rest follows ``speed`` times faster.

    One mapping for every timestamp of every message, so the recorded spacing and order of all
    of them is kept exactly (a sync's Kalman steps and prediction see the recorded sample times,
    whatever the replay's own scheduling jitter); and a replayed robot's states map back onto
    the recording's time with ``to_recorded``, to compare them with the recorded ones.
    """

    recorded_start_ns: int
    epoch_start_ns: int  # time.time_ns() at the start
    perf_start_ns: int  # time.perf_counter_ns() at the same moment, for the pacing
    speed: float = 1.0

    @classmethod
    def starting_now(cls, recorded_start_ns: int, speed: float = 1.0) -> ReplayClock:
        return cls(recorded_start_ns, time.time_ns(), time.perf_counter_ns(), speed)

    def _elapsed_ns(self, recorded_ns: int) -> int:
        return round((recorded_ns - self.recorded_start_ns) / self.speed)

    def to_replay(self, recorded_ns: int) -> int:
        """The epoch time [ns] at which a recorded instant is replayed."""
        return self.epoch_start_ns + self._elapsed_ns(recorded_ns)

    def to_recorded(self, replay_ns: int) -> int:
        """The recorded instant [epoch ns of the recording] a replay time corresponds to."""
        return self.recorded_start_ns + round((replay_ns - self.epoch_start_ns) * self.speed)

    def due_perf_ns(self, recorded_ns: int) -> int:
        """When (perf_counter_ns) a message with this recorded publish time is due."""
        return self.perf_start_ns + self._elapsed_ns(recorded_ns)


def retime(data: bytes, clock: Callable[[int], int] | None, to_session: str | None) -> bytes:
    """The payload with every timestamp (each top-level ``*_ts_ns``) mapped by ``clock`` (e.g.
    ``ReplayClock.to_replay``; None keeps them) and its session renamed, so that recorded input
    looks live to services that compare timestamps with the clock. Payloads that are not JSON
    objects are returned unchanged (a faithful replay of garbage)."""
    try:
        obj = json.loads(data)
    except ValueError:
        return data
    if not isinstance(obj, dict):
        return data
    if clock is not None:
        for field, value in obj.items():
            if field.endswith("_ts_ns") and isinstance(value, int) and value > 0:
                obj[field] = clock(value)
    if to_session is not None and "session" in obj:
        obj["session"] = to_session
    return json.dumps(obj, separators=(",", ":")).encode()


@dataclass
class ReplayResult:
    count: int = 0  # messages published
    clock: ReplayClock | None = None  # None if there was nothing to replay
    max_late_s: float = 0.0  # the latest a message went out after it was due (a stalled replay)


def replay(
    session: zenoh.Session,
    messages: Iterable[RecordedMessage],
    speed: float = 1.0,
    to_session: str | None = None,
    stop: threading.Event | None = None,
    live_timestamps: bool = True,
    realtime: bool = False,
) -> ReplayResult:
    """Publish recorded messages with their original spacing divided by ``speed``.

    The spacing is the senders' (publish times): a recorder that fell behind and received a burst
    does not turn it into a burst on replay. Messages go out in the recording's order. The clock
    starts with the first message, however long finding it in the file took.

    With ``live_timestamps`` (default) every timestamp is mapped through the replay's clock
    (:class:`ReplayClock`): each message is as old, when it is due, as it was when it was sent.

    ``realtime``: pace from a SCHED_FIFO thread where permitted, like the services' 1 kHz loops
    (at normal priority, on a loaded host, messages went out up to ~40 ms late), then back to
    normal priority. Give the messages as a list if they must go out on time: reading the next
    chunk of a file takes a few tens of milliseconds."""
    if speed <= 0:
        raise ValueError(f"speed must be positive, got {speed}")
    realtime = realtime and request_realtime()
    try:
        return _replay(session, messages, speed, to_session, stop, live_timestamps)
    finally:
        if realtime:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _replay(
    session: zenoh.Session,
    messages: Iterable[RecordedMessage],
    speed: float,
    to_session: str | None,
    stop: threading.Event | None,
    live_timestamps: bool,
) -> ReplayResult:
    publishers: dict[str, zenoh.Publisher] = {}
    result = ReplayResult()
    for msg in messages:
        if stop is not None and stop.is_set():
            break
        if result.clock is None:
            result.clock = ReplayClock.starting_now(msg.due_ns, speed)
        key = retarget(msg.key, to_session)
        if key not in publishers:
            publishers[key] = session.declare_publisher(key, express=True)
        due = result.clock.due_perf_ns(msg.due_ns)
        delay = due - time.perf_counter_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        result.max_late_s = max(result.max_late_s, (time.perf_counter_ns() - due) / 1e9)
        data = msg.data
        if live_timestamps or to_session is not None:
            data = retime(data, result.clock.to_replay if live_timestamps else None, to_session)
        publishers[key].put(data)
        result.count += 1
    return result
