"""Replay a recording into a fresh sync + robot (or robot alone)
and compare the robot's path with the recorded one."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import zenoh
from pydantic import ValidationError

from schemas.keys import SessionKeys, split_key
from schemas.messages import RobotState
from teleop.recording.read import RecordedMessage, read_recording, selected
from teleop.recording.replay import ReplayClock

#: What the robot host receives from the operator host. Replayed into a fresh sync + robot, they
#: drive it as in the recorded run (``teleop replay --compare``).
ROBOT_INPUTS = ("arm/increment", "grip", "cmd")


#: What the robot bridge alone receives: replayed into a fresh robot (no sync), they drive it as
#: in the recorded run (``teleop replay --compare --only robot/target --only cmd``).
ROBOT_BRIDGE_INPUTS = ("robot/target", "cmd")


def sync_takes(
    targets: Iterator[bytes], seen: list[tuple[int, bool]] | None = None
) -> dict[int, int]:
    """When a sync took each increment, from its RobotTarget payloads: source_ts_ns -> the
    publish time of the first engaged target that shows it (its ``source_ts_ns``: the newest
    increment that influenced it). ``seen`` collects (publish time, engaged) of every target."""
    first: dict[int, int] = {}
    for data in targets:
        try:
            target = json.loads(data)
            source, published, engaged = (
                target["source_ts_ns"],
                target["publish_ts_ns"],
                target["engaged"] is True,
            )
        except (ValueError, KeyError, TypeError):
            continue
        if seen is not None:
            seen.append((published, engaged))
        if engaged and source and published < first.get(source, published + 1):
            first[source] = published
    return first


def as_the_robot_host_took_them(
    path: Path, messages: list[RecordedMessage]
) -> list[RecordedMessage]:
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
    first_use = sync_takes(
        (msg.data for msg in read_recording(path, include=["robot/target"])), targets
    )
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
    #: fraction of the recorded engaged states' source instants (of the replayed increments) that
    #: replayed states derive from too
    shared_sources: float

    def summary(self) -> str:
        return (
            f"robot path: {self.compared} recorded states over "
            f"{self.span_s:.1f} s, TCP travel {self.travel_m * 1e3:.1f} mm; "
            f"replayed path within {self.max_deviation_m * 1e3:.3f} mm (max, at "
            f"{self.max_at_s:.2f} s; RMS {self.rms_deviation_m * 1e3:.3f} mm); "
            f"{self.shared_sources:.0%} of the recorded source instants shared"
        )


def compare_paths(
    recorded: list[RobotState],
    replayed: list[RobotState],
    clock: ReplayClock,
    replayed_sources: set[int] | None = None,
) -> PathComparison:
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
        raise ValueError(
            "no robot states to compare: "
            + ("none recorded" if not recorded else "the replayed robot published none")
        )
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
    at = np.column_stack(
        [np.interp(t, (t_replayed - t0) / 1e9, p_replayed[:, i]) for i in range(3)]
    )
    deviation = np.linalg.norm(at - p_recorded, axis=1)
    sources = {s.source_ts_ns for s, keep in zip(recorded, inside) if keep and s.engaged}
    if replayed_sources is not None:
        sources &= replayed_sources
    shared = sources & {clock.to_recorded(s.source_ts_ns) for s in replayed if s.engaged}
    return PathComparison(
        compared=int(inside.sum()),
        span_s=float(t[-1]),
        travel_m=float(np.linalg.norm(p_recorded - p_recorded[0], axis=1).max()),
        max_deviation_m=float(deviation.max()),
        rms_deviation_m=float(np.sqrt(np.mean(deviation**2))),
        max_at_s=float(t[deviation.argmax()]),
        shared_sources=len(shared) / len(sources) if sources else 0.0,
    )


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

    def __init__(
        self,
        session: zenoh.Session,
        path: Path,
        to_session: str | None,
        include: list[str] | None = None,
        exclude: list[str] | None = None,
    ):
        if selected("robot/state", include, exclude):
            raise ValueError(
                "a comparison needs the replayed robot's own states: replay its inputs only "
                f"(e.g. {' '.join('--only ' + k for k in ROBOT_INPUTS)})"
            )
        #: the recorded targets are replayed: a robot alone follows them, no sync runs
        self.robot_alone = selected("robot/target", include, exclude)
        upstream = "robot/target" if self.robot_alone else "arm/increment"
        recorded_session, self.recorded = recorded_robot_states(path)
        messages = [
            json.loads(m.data)
            for m in read_recording(path, include=[upstream])
            if selected(upstream, include, exclude) and m.data[:1] == b"{"
        ]
        #: the source instants the replayed messages derive from (increments: their own)
        self.sources = {i.get("source_ts_ns") for i in messages}
        seqs = sorted({i.get("seq") for i in messages if isinstance(i.get("seq"), int)})
        #: replayed messages missing from the recording (seq gaps: lost on the way or by a recorder
        #: that fell behind)
        self.missing = seqs[-1] - seqs[0] + 1 - len(seqs) if seqs else 0
        self._recorded_takes = (
            {}
            if self.robot_alone
            else sync_takes(m.data for m in read_recording(path, include=["robot/target"]))
        )
        #: of missing increments, the ones the recorded sync took (the others it lost too: a replay
        #: without them is faithful). A missing 1 kHz target
        #: only holds the previous one a tick longer.
        self.missing_taken = len(set(self._recorded_takes) - self.sources)
        self.keys = SessionKeys(to_session or recorded_session)
        self.replayed: list[RobotState] = []
        self._targets: list[bytes] = []  # the replayed sync's RobotTarget payloads
        times = [s.measured_ts_ns for s in self.recorded]
        backlog = (
            int((max(times) - min(times)) / 1e9 * 1500) + 10_000
        )  # the whole replay's 1 kHz targets
        self._state_sub = session.declare_subscriber(
            self.keys.robot_state, zenoh.handlers.FifoChannel(backlog)
        )
        self._target_sub = (
            None
            if self.robot_alone
            else session.declare_subscriber(
                self.keys.robot_target, zenoh.handlers.FifoChannel(backlog)
            )
        )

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
        replayed = {
            clock.to_recorded(s): clock.to_recorded(t)
            for s, t in sync_takes(iter(self._targets)).items()
        }
        return np.array(
            [(replayed[s] - t) / 1e6 for s, t in self._recorded_takes.items() if s in replayed]
        )

    def apply_offsets_ms(self, clock: ReplayClock) -> np.ndarray:
        """The same for the robots: when the replayed robot first used a target derived from an
        increment minus when the recorded one did (the states' ``source_applied_ts_ns``) [ms]."""
        self._collect()
        recorded = {
            s.source_ts_ns: s.source_applied_ts_ns
            for s in self.recorded
            if s.engaged and s.source_applied_ts_ns
        }
        replayed = {
            clock.to_recorded(s.source_ts_ns): clock.to_recorded(s.source_applied_ts_ns)
            for s in self.replayed
            if s.engaged and s.source_applied_ts_ns
        }
        return np.array([(replayed[s] - t) / 1e6 for s, t in recorded.items() if s in replayed])

    def takes_summary(self, clock: ReplayClock | None) -> str | None:
        """One line on :meth:`take_offsets_ms` (a sync replayed) and :meth:`apply_offsets_ms`;
        None if nothing was taken by both."""
        if clock is None:
            return None
        applied = abs(self.apply_offsets_ms(clock))
        if self.robot_alone:
            return (
                (
                    f"the replayed robot applied {applied.size} increments' "
                    f"targets {_within(applied)} of when the recorded one did"
                )
                if applied.size
                else None
            )
        offsets = abs(self.take_offsets_ms(clock))
        if not offsets.size:
            return None
        line = (
            f"the replayed sync took {offsets.size} increments "
            f"{_within(offsets)} of when the recorded one did"
        )
        if applied.size:
            line += f", the replayed robot applied {applied.size} of them {_within(applied)}"
        return line

    def missing_summary(self) -> str | None:
        """One line on what the replay could not send (:attr:`missing`); None if nothing."""
        if not self.missing:
            return None
        if self.robot_alone:
            return f"the recording misses {self.missing} robot targets (seq gaps)"
        return (
            f"the recording misses {self.missing} increments (seq gaps), "
            f"{self.missing_taken} of them taken by the recorded sync"
        )

    def compare(self, clock: ReplayClock | None) -> PathComparison:
        """``clock``: the replay's (None: nothing was replayed, a ValueError)."""
        if clock is None:
            raise ValueError("nothing was replayed: no message matched the selection")
        self._collect()
        return compare_paths(self.recorded, list(self.replayed), clock, self.sources)
