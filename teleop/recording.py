"""Record every message of a session to MCAP, and replay it with the original timing.

The MCAP file holds one channel per key (topic = the key expression, message encoding ``json``,
schema = the message's JSON Schema), log time = receive time, publish time = the sender's
``publish_ts_ns``. Payloads are stored as received, so a replay puts exactly the same bytes on
the bus: any single service can then be run in isolation on recorded input. Foxglove and the
``mcap`` CLI open these files too.
"""

from __future__ import annotations

import fnmatch
import json
import logging
import os
import struct
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import Writer
from pydantic import ValidationError

from common.rate import request_realtime
from schemas.keys import ROOT, SessionKeys, model_of, split_key
from schemas.messages import RobotState

log = logging.getLogger("recording")
PROFILE = "armband-teleop"


#: Samples the recorder may fall behind by before zenoh waits for it (~45 s of a whole session).
RECORDER_BACKLOG = 1 << 16


class McapRecorder:
    """Subscribes to ``teleop/<session>/**`` and writes each sample from its own thread.

    The samples wait in a native zenoh FIFO channel, not in a Python callback: zenoh's receive
    thread then never waits for the GIL, so a recorder whose process is short of CPU falls
    behind (log time = when it took the sample) instead of holding up its link. The router may
    still drop samples for a link that carries a whole session (~1.5 kHz, two thirds of it the
    1 kHz robot targets) when it is itself short of CPU (zenoh drops after 1 ms of a full
    queue); with ``inputs_session`` (a second session, its own link) the robot host's inputs
    (increments, grip, commands) come over a link as quiet as the sync's own, so a recording
    holds them as completely as the sync received them.
    Once subscribed it declares the liveliness token ``alive/recorder``, so that an operator can
    wait for it like for a service (``ingest --wait-for ...,recorder``) and nothing is missed."""

    def __init__(self, session: zenoh.Session, keys: SessionKeys, path: Path,
                 inputs_session: zenoh.Session | None = None):
        self.path = path
        self.count = 0
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile=PROFILE)
        self._lock = threading.Lock()  # one MCAP writer, one thread per subscription
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        inputs = (keys.arm_increment, keys.grip, keys.command) if inputs_session is not None else ()
        self._subs = [(session.declare_subscriber(keys.all, zenoh.handlers.FifoChannel(RECORDER_BACKLOG)), set(inputs))]
        self._subs += [(inputs_session.declare_subscriber(key, zenoh.handlers.FifoChannel(RECORDER_BACKLOG)), set())
                       for key in inputs]
        self._threads = [threading.Thread(target=self._write_loop, args=sub, name="mcap-writer", daemon=True)
                         for sub in self._subs]
        for thread in self._threads:
            thread.start()
        self._token = session.liveliness().declare_token(keys.alive("recorder"))

    def _channel(self, key: str) -> int:
        if key not in self._channels:
            model = model_of(key)
            schema_id = 0
            if model is not None:
                if model.__name__ not in self._schemas:
                    self._schemas[model.__name__] = self._writer.register_schema(
                        name=model.__name__, encoding="jsonschema",
                        data=json.dumps(model.model_json_schema()).encode())
                schema_id = self._schemas[model.__name__]
            self._channels[key] = self._writer.register_channel(topic=key, message_encoding="json",
                                                                schema_id=schema_id)
        return self._channels[key]

    def _write_loop(self, sub: zenoh.Subscriber, skip: set[str]) -> None:
        """``skip``: keys that another subscription records."""
        for sample in sub:  # ends when the subscriber is undeclared and the channel drained
            key = str(sample.key_expr)
            if sample.kind != zenoh.SampleKind.PUT or key in skip:
                continue
            log_time, data = time.time_ns(), sample.payload.to_bytes()
            publish_time = _publish_time(data, log_time)
            with self._lock:
                self._writer.add_message(self._channel(key), log_time=log_time, data=data,
                                         publish_time=publish_time, sequence=self.count)
                self.count += 1

    def close(self) -> None:
        self._token.undeclare()
        for sub, _ in self._subs:
            sub.undeclare()
        for thread in self._threads:
            thread.join()
        self._writer.finish()
        self._file.close()


def _publish_time(data: bytes, default: int) -> int:
    """The sender's publish_ts_ns, without validating the whole message."""
    try:
        value = json.loads(data).get("publish_ts_ns")
    except (ValueError, AttributeError):
        return default
    return value if isinstance(value, int) and value > 0 else default


@dataclass(frozen=True)
class RecordedMessage:
    key: str
    log_time_ns: int  # when the recorder received it
    publish_time_ns: int  # when the sender sent it (its publish_ts_ns), else the log time
    data: bytes
    replay_ns: int = 0  # the recorded instant to replay it at, if not its publish time

    @property
    def due_ns(self) -> int:
        return self.replay_ns or self.publish_time_ns


def _selected(suffix: str, include: list[str] | None, exclude: list[str] | None) -> bool:
    return ((not include or any(fnmatch.fnmatch(suffix, p) for p in include))
            and not (exclude and any(fnmatch.fnmatch(suffix, p) for p in exclude)))


def read_recording(path: Path, include: list[str] | None = None,
                   exclude: list[str] | None = None) -> Iterator[RecordedMessage]:
    """Messages of an MCAP recording in log-time order; ValueError on a file that is not one.

    ``include``/``exclude`` are glob patterns on the key's suffix after ``teleop/<session>/``
    (e.g. ``imu/*``). The reader skips the other channels' chunks where the file's index allows:
    a few increments among a minute of 1 kHz robot targets come out at once.
    """
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            topics = None if summary is None else [
                c.topic for c in summary.channels.values() if _selected(split_key(c.topic)[1], include, exclude)]
            if topics == []:
                return
            for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                if _selected(split_key(channel.topic)[1], include, exclude):
                    yield RecordedMessage(channel.topic, message.log_time, message.publish_time, message.data)
    except (McapError, EOFError, struct.error, ValueError) as exc:  # struct.error: file cut short
        raise ValueError(f"{path}: not a readable MCAP recording, truncated or corrupt ({exc})") from exc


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
    def starting_now(cls, recorded_start_ns: int, speed: float = 1.0) -> "ReplayClock":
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


def replay(session: zenoh.Session, messages: Iterable[RecordedMessage], speed: float = 1.0,
           to_session: str | None = None, stop: threading.Event | None = None,
           live_timestamps: bool = True, realtime: bool = False) -> ReplayResult:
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


def _replay(session: zenoh.Session, messages: Iterable[RecordedMessage], speed: float,
            to_session: str | None, stop: threading.Event | None, live_timestamps: bool) -> ReplayResult:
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


#: What the robot host receives from the operator host. Replayed into a fresh sync + robot, they
#: drive it as in the recorded run (``teleop replay --compare``).
ROBOT_INPUTS = ("arm/increment", "grip", "cmd")
#: What the robot bridge alone receives: replayed into a fresh robot (no sync), they drive it as
#: in the recorded run (``teleop replay --compare --only robot/target --only cmd``).
ROBOT_BRIDGE_INPUTS = ("robot/target", "cmd")


def sync_takes(targets: Iterator[bytes], seen: list[tuple[int, bool]] | None = None) -> dict[int, int]:
    """When a sync took each increment, from its RobotTarget payloads: source_ts_ns -> the
    publish time of the first engaged target that shows it (its ``source_ts_ns``: the newest
    increment that influenced it). ``seen`` collects (publish time, engaged) of every target."""
    first: dict[int, int] = {}
    for data in targets:
        try:
            target = json.loads(data)
            source, published, engaged = target["source_ts_ns"], target["publish_ts_ns"], target["engaged"] is True
        except (ValueError, KeyError, TypeError):
            continue
        if seen is not None:
            seen.append((published, engaged))
        if engaged and source and published < first.get(source, published + 1):
            first[source] = published
    return first


def as_the_robot_host_took_them(path: Path, messages: list[RecordedMessage]) -> list[RecordedMessage]:
    """``messages`` (of the recording at ``path``), each increment due when the recorded sync
    took it rather than when it was sent; in the order they are due.

    The sync's target depends on when the increments arrive, not only on their timestamps: it
    carries its newest estimate forward (at most ``max_prediction_s`` past its sample) until the
    next increment arrives and blends onto that one from the tick it arrived. So an increment
    held up on the way (a loaded host: 20-60 ms, a few times a run) bends the recorded path, and
    a replay sent on time would not. The recording shows when the sync took each increment: the
    first engaged robot target whose ``source_ts_ns`` (the newest increment that influenced it)
    is that increment's. An increment is due then, less the run's typical delivery time (the
    median of those delays), and never before it was published: a regular delivery is replayed
    as it was sent, a held-up one as held up. One the sync took together with a later one (in
    the same tick) is due with it. Increments while the sync was not engaged (its targets then
    derive from no increment) and the other keys keep their publish times.
    """
    targets: list[tuple[int, bool]] = []  # (publish time, engaged)
    first_use = sync_takes((msg.data for msg in read_recording(path, include=["robot/target"])), targets)
    targets.sort()
    target_times = np.array([t for t, _ in targets], dtype=np.int64)

    def in_engagement(t_ns: int) -> bool:  # the newest target before t_ns was engaged
        i = int(np.searchsorted(target_times, t_ns)) - 1
        return i >= 0 and targets[i][1]

    increments: list[tuple[int, int]] = []  # (source time, index in messages)
    for i, msg in enumerate(messages):
        if split_key(msg.key)[1] == "arm/increment":
            try:
                increments.append((int(json.loads(msg.data)["source_ts_ns"]), i))
            except (ValueError, KeyError, TypeError):
                continue
    delays = [first_use[s] - messages[i].publish_time_ns for s, i in increments if s in first_use]
    delivery_ns = int(np.median(delays)) if delays else 0
    due = {}
    later = None  # when the next increment (in source order) is due, if the sync was engaged
    for source, i in sorted(increments, reverse=True):
        published = messages[i].publish_time_ns
        if source in first_use:
            due[i] = later = max(published, first_use[source] - delivery_ns)
        elif in_engagement(published):
            due[i] = later = published if later is None else max(published, later)
        else:
            later = None
    paced = [replace(msg, replay_ns=due[i]) if i in due else msg for i, msg in enumerate(messages)]
    return sorted(paced, key=lambda m: m.due_ns)


@dataclass(frozen=True)
class PathComparison:
    """A replayed robot's TCP path against the recorded one (see :func:`compare_paths`)."""

    compared: int  # recorded states inside the replayed path's time span
    span_s: float  # the time they cover [s]
    travel_m: float  # the recorded TCP's farthest distance from where the span starts [m]
    max_deviation_m: float
    rms_deviation_m: float
    max_at_s: float  # when the largest deviation was, from the span's start [s]
    shared_sources: float  # fraction of the recorded engaged states' source instants (of the replayed increments) that replayed states derive from too

    def summary(self) -> str:
        return (f"robot path: {self.compared} recorded states over {self.span_s:.1f} s, TCP travel "
                f"{self.travel_m * 1e3:.1f} mm; replayed path within {self.max_deviation_m * 1e3:.3f} mm "
                f"(max, at {self.max_at_s:.2f} s; RMS {self.rms_deviation_m * 1e3:.3f} mm); "
                f"{self.shared_sources:.0%} of the recorded source instants shared")


def compare_paths(recorded: list[RobotState], replayed: list[RobotState], clock: ReplayClock,
                  replayed_sources: set[int] | None = None) -> PathComparison:
    """Each recorded robot state against the replayed TCP path at the same recorded instant.

    The replayed states' ``measured_ts_ns`` are mapped back onto the recording's time through
    the replay's clock, the same mapping that shifted every replayed timestamp; the replayed
    path is interpolated linearly between its 100 Hz states at each recorded state's instant.
    ``shared_sources`` checks that alignment: the replayed states' ``source_ts_ns`` mapped back
    are the recorded increments' own source instants when both robots followed the same ones;
    ``replayed_sources`` (the recorded source instants of the increments replayed) leaves out
    those of increments the recorder missed, which no replay can follow.
    """
    if not recorded or not replayed:
        raise ValueError("no robot states to compare: "
                         + ("none recorded" if not recorded else "the replayed robot published none"))
    recorded = sorted(recorded, key=lambda s: s.measured_ts_ns)
    replayed = sorted(replayed, key=lambda s: s.measured_ts_ns)
    t_replayed = np.array([clock.to_recorded(s.measured_ts_ns) for s in replayed], dtype=np.int64)
    t_recorded = np.array([s.measured_ts_ns for s in recorded], dtype=np.int64)
    inside = (t_recorded >= t_replayed[0]) & (t_recorded <= t_replayed[-1])
    if not inside.any():
        raise ValueError("the replayed robot's states do not overlap the recorded ones in time")
    t0 = t_recorded[inside][0]
    t = (t_recorded[inside] - t0) / 1e9
    p_recorded = np.array([s.ee_position_m for s in recorded])[inside]
    p_replayed = np.array([s.ee_position_m for s in replayed])
    at = np.column_stack([np.interp(t, (t_replayed - t0) / 1e9, p_replayed[:, i]) for i in range(3)])
    deviation = np.linalg.norm(at - p_recorded, axis=1)
    sources = {s.source_ts_ns for s, keep in zip(recorded, inside) if keep and s.engaged}
    if replayed_sources is not None:
        sources &= replayed_sources
    shared = sources & {clock.to_recorded(s.source_ts_ns) for s in replayed if s.engaged}
    return PathComparison(
        compared=int(inside.sum()), span_s=float(t[-1]),
        travel_m=float(np.linalg.norm(p_recorded - p_recorded[0], axis=1).max()),
        max_deviation_m=float(deviation.max()), rms_deviation_m=float(np.sqrt(np.mean(deviation**2))),
        max_at_s=float(t[deviation.argmax()]), shared_sources=len(shared) / len(sources) if sources else 0.0)


def recorded_robot_states(path: Path) -> tuple[str, list[RobotState]]:
    """(session id, its valid RobotStates) of a recording; ValueError if it holds none."""
    session, states = None, []
    for msg in read_recording(path, include=["robot/state"]):
        session = split_key(msg.key)[0]
        try:
            states.append(RobotState.model_validate_json(msg.data))
        except ValidationError:
            continue
    if not states:
        raise ValueError(f"{path}: no robot states recorded, nothing to compare the replay with")
    return session, states


def _within(offsets_ms: np.ndarray) -> str:
    return f"within {offsets_ms.max():.1f} ms (p95 {np.percentile(offsets_ms, 95):.1f} ms)"


class ReplayCheck:
    """``teleop replay --compare``: collects the robot states (and the sync's targets) of the
    session a replay drives (create it before replaying), then compares their path with the
    recorded one.

    What the session runs follows from what is replayed: the recorded robot targets
    (:data:`ROBOT_BRIDGE_INPUTS`) drive a robot alone; the increments (:data:`ROBOT_INPUTS`) a
    sync + robot, whose takes of the increments are then compared with the recorded sync's too.

    They wait in native zenoh FIFO channels until the replay has ended: no Python runs on a zenoh
    thread meanwhile, so none holds the GIL the replay's real-time pacing thread needs (with a
    Python callback per 1 kHz target, the replay went out up to ~45 ms late on a loaded host)."""

    def __init__(self, session: zenoh.Session, path: Path, to_session: str | None,
                 include: list[str] | None = None, exclude: list[str] | None = None):
        if _selected("robot/state", include, exclude):
            raise ValueError("a comparison needs the replayed robot's own states: replay its inputs only "
                             f"(e.g. {' '.join('--only ' + k for k in ROBOT_INPUTS)})")
        #: the recorded targets are replayed: a robot alone follows them, no sync runs
        self.robot_alone = _selected("robot/target", include, exclude)
        upstream = "robot/target" if self.robot_alone else "arm/increment"
        recorded_session, self.recorded = recorded_robot_states(path)
        messages = [json.loads(m.data) for m in read_recording(path, include=[upstream])
                    if _selected(upstream, include, exclude) and m.data[:1] == b"{"]
        #: the source instants the replayed messages derive from (increments: their own)
        self.sources = {i.get("source_ts_ns") for i in messages}
        seqs = sorted({i.get("seq") for i in messages if isinstance(i.get("seq"), int)})
        #: replayed messages missing from the recording (seq gaps: lost on the way or by a recorder
        #: that fell behind)
        self.missing = seqs[-1] - seqs[0] + 1 - len(seqs) if seqs else 0
        self._recorded_takes = {} if self.robot_alone else sync_takes(
            m.data for m in read_recording(path, include=["robot/target"]))
        #: of missing increments, the ones the recorded sync took (the others it lost too: a replay
        #: without them is faithful). A missing 1 kHz target only holds the previous one a tick longer.
        self.missing_taken = len(set(self._recorded_takes) - self.sources)
        self.keys = SessionKeys(to_session or recorded_session)
        self.replayed: list[RobotState] = []
        self._targets: list[bytes] = []  # the replayed sync's RobotTarget payloads
        times = [s.measured_ts_ns for s in self.recorded]
        backlog = int((max(times) - min(times)) / 1e9 * 1500) + 10_000  # the whole replay's 1 kHz targets
        self._state_sub = session.declare_subscriber(self.keys.robot_state, zenoh.handlers.FifoChannel(backlog))
        self._target_sub = None if self.robot_alone else session.declare_subscriber(
            self.keys.robot_target, zenoh.handlers.FifoChannel(backlog))

    def _collect(self) -> None:
        """Take what the subscriptions hold (invalid states are left out)."""
        while (sample := self._state_sub.try_recv()) is not None:
            try:
                self.replayed.append(RobotState.model_validate_json(sample.payload.to_bytes()))
            except ValidationError:
                continue
        while self._target_sub is not None and (sample := self._target_sub.try_recv()) is not None:
            self._targets.append(sample.payload.to_bytes())

    def take_offsets_ms(self, clock: ReplayClock) -> np.ndarray:
        """For each increment both syncs took: when the replayed one took it minus when the
        recorded one did, on the recording's time [ms] (see :func:`sync_takes`). The replay
        reproduces the path only if these stay within a few milliseconds."""
        self._collect()
        replayed = {clock.to_recorded(s): clock.to_recorded(t) for s, t in sync_takes(iter(self._targets)).items()}
        return np.array([(replayed[s] - t) / 1e6 for s, t in self._recorded_takes.items() if s in replayed])

    def apply_offsets_ms(self, clock: ReplayClock) -> np.ndarray:
        """The same for the robots: when the replayed robot first used a target derived from an
        increment minus when the recorded one did (the states' ``source_applied_ts_ns``) [ms]."""
        self._collect()
        recorded = {s.source_ts_ns: s.source_applied_ts_ns for s in self.recorded if s.engaged and s.source_applied_ts_ns}
        replayed = {clock.to_recorded(s.source_ts_ns): clock.to_recorded(s.source_applied_ts_ns)
                    for s in self.replayed if s.engaged and s.source_applied_ts_ns}
        return np.array([(replayed[s] - t) / 1e6 for s, t in recorded.items() if s in replayed])

    def takes_summary(self, clock: ReplayClock | None) -> str | None:
        """One line on :meth:`take_offsets_ms` (a sync replayed) and :meth:`apply_offsets_ms`;
        None if nothing was taken by both."""
        if clock is None:
            return None
        applied = abs(self.apply_offsets_ms(clock))
        if self.robot_alone:
            return (f"the replayed robot applied {applied.size} increments' targets {_within(applied)} "
                    "of when the recorded one did") if applied.size else None
        offsets = abs(self.take_offsets_ms(clock))
        if not offsets.size:
            return None
        line = f"the replayed sync took {offsets.size} increments {_within(offsets)} of when the recorded one did"
        if applied.size:
            line += f", the replayed robot applied {applied.size} of them {_within(applied)}"
        return line

    def missing_summary(self) -> str | None:
        """One line on what the replay could not send (:attr:`missing`); None if nothing."""
        if not self.missing:
            return None
        if self.robot_alone:
            return f"the recording misses {self.missing} robot targets (seq gaps)"
        return (f"the recording misses {self.missing} increments (seq gaps), "
                f"{self.missing_taken} of them taken by the recorded sync")

    def compare(self, clock: ReplayClock | None) -> PathComparison:
        """``clock``: the replay's (None: nothing was replayed, a ValueError)."""
        if clock is None:
            raise ValueError("nothing was replayed: no message matched the selection")
        self._collect()
        return compare_paths(self.recorded, list(self.replayed), clock, self.sources)
