"""The fault bench's measurements, on recorded arrays (no I/O).

Offsets: T_R and T_H are displacements since the robot engaged, T_R of the robot's TCP in each
robot state, T_H of the operator's true wrist at the *source time* of that state (the operator
sample behind the target the robot followed, RobotState.source_ts_ns), not at its measured time:
how late the operator's samples arrived (an operator process behind its script on a loaded
machine, network delay) is then no offset, only where the robot ends up for a given wrist pose.
The offset at rest is T_R − T_H averaged over the states that derive from the last samples of a
hold, when a robot that tracks without offset has caught up.
"""

from __future__ import annotations

import numpy as np

from common.quaternion import IDENTITY
from schemas.messages import ArmIncrement, Command, CommandKind, RobotStatus
from services.sync import PaperFilter, Synchroniser
from teleop.bench.filters import robot_at_rest
from teleop.faults.probe import RobotSamples

#: Averaging window of an offset at rest [s].
REST_WINDOW_S = 0.2


def split_by_process(samples: RobotSamples) -> list[RobotSamples]:
    """One run of samples per robot process (its seq restarts at 0 when it is restarted)."""
    if not len(samples):
        return []
    cuts = np.flatnonzero(np.diff(samples.seq) < 0) + 1
    bounds = [0, *cuts.tolist(), len(samples)]
    return [samples.select(slice(i, j)) for i, j in zip(bounds[:-1], bounds[1:])]


def max_speed_m_s(samples: RobotSamples, window_s: float = 0.03) -> float:
    """Largest TCP speed [m/s] over spans of at least ``window_s`` (within each robot process).

    A span of a few state periods, not one: the state thread samples the 1 kHz loop at wall-clock
    instants, so one 10 ms period may hold 9 or 11 control ticks of motion.
    """
    best = 0.0
    for run in split_by_process(samples):
        t = run.t_ns
        if len(t) < 2:
            continue
        j = np.searchsorted(t, t + int(window_s * 1e9))
        ok = j < len(t)
        i, j = np.flatnonzero(ok), j[ok]
        if len(i):
            speed = np.linalg.norm(run.p_m[j] - run.p_m[i], axis=1) / ((t[j] - t[i]) / 1e9)
            best = max(best, float(speed.max()))
    return best


def drift_m(samples: RobotSamples) -> float:
    """Largest distance of the TCP from where it was at the first sample [m] (0 without samples)."""
    if not len(samples):
        return 0.0
    return float(np.linalg.norm(samples.p_m - samples.p_m[0], axis=1).max())


def statuses(samples: RobotSamples) -> list[str]:
    """The distinct statuses seen, in order of first appearance."""
    seen: list[str] = []
    for s in samples.status.tolist():
        name = RobotStatus(s).name
        if name not in seen:
            seen.append(name)
    return seen


def source_aligned(
    truth_t_ns: np.ndarray, truth_p: np.ndarray, robot: RobotSamples, engage_ns: int
) -> tuple[RobotSamples, np.ndarray]:
    """The engaged robot states of the engagement starting at ``engage_ns`` [measured time] and
    their T_R − T_H [m], (n, 3): both displacements zero at the first of them.

    Only engaged states (the robot following: not braking for stale targets either) that derive
    from an operator sample within the truth's span.
    """
    span = robot.select(
        (robot.t_ns >= engage_ns)
        & robot.engaged
        & (robot.source_ns >= truth_t_ns[0])
        & (robot.source_ns <= truth_t_ns[-1])
    )
    if not len(span):
        raise ValueError(
            f"no engaged robot state after {engage_ns} derives from an operator sample"
        )
    human = np.column_stack(
        [np.interp(span.source_ns, truth_t_ns, truth_p[:, i]) for i in range(3)]
    )
    return span, (span.p_m - span.p_m[0]) - (human - human[0])


def offset_at_rest_m(
    truth_t_ns: np.ndarray,
    truth_p: np.ndarray,
    robot: RobotSamples,
    engage_ns: int,
    at_ns: int,
    window_s: float = REST_WINDOW_S,
) -> np.ndarray:
    """Mean T_R − T_H [m] over the robot states that derive from the operator's samples of the
    ``window_s`` before ``at_ns`` [operator time],
    displacements since the engage at ``engage_ns``."""
    span, error = source_aligned(truth_t_ns, truth_p, robot, engage_ns)
    rest = (span.source_ns >= at_ns - int(window_s * 1e9)) & (span.source_ns <= at_ns)
    if not rest.any():
        raise ValueError(
            f"no engaged robot state derives from the operator's {window_s:g} s before {at_ns} "
            f"(robot states derive from samples up to {int(span.source_ns.max())}, "
            f"truth up to {int(truth_t_ns[-1])})"
        )
    return error[rest].mean(axis=0)


def tracking_rmse_m(
    truth_t_ns: np.ndarray, truth_p: np.ndarray, robot: RobotSamples, engage_ns: int, end_ns: int
) -> float:
    """3-D RMS of T_R − T_H [m] from the engage up to operator time ``end_ns`` (the robot's lag
    behind the target counts as error, the operator samples' delivery does not)."""
    span, error = source_aligned(truth_t_ns, truth_p, robot, engage_ns)
    error = error[span.source_ns <= end_ns]
    return float(np.sqrt(np.mean(np.sum(error**2, axis=1))))


def measured_at_source_ns(robot: RobotSamples, source_ns: int) -> int | None:
    """Measured time of the first engaged state that derives from an operator sample at or after
    ``source_ns`` (when the robot had the operator's data up to then); None if none has yet."""
    hit = robot.engaged & (robot.source_ns >= source_ns)
    return int(robot.t_ns[int(hit.argmax())]) if hit.any() else None


def paper_filter_offsets_m(
    increments: list[tuple[int, ArmIncrement]],
    engage_recv_ns: int,
    truth_t_ns: np.ndarray,
    truth_p: np.ndarray,
    at_ns: list[int],
) -> list[np.ndarray]:
    """What the paper's filter (pure increments, eq. 12-17) makes of the increments the bench
    received: its target's displacement minus the wrist's [m], for each operator time ``at_ns``.

    The real Synchroniser with the PaperFilter, fed in arrival order (so lost, duplicated and
    reordered increments are handled exactly as the sync service would), engaged at
    ``engage_recv_ns``; each ``at_ns`` is judged when the first increment from a sample at or
    after it has arrived, against the wrist at the source time of the target (as the robot's
    offsets are), displacements counted from the source time of the increment the engagement
    references (the synchroniser's choice: the first target that derives from a sample).
    """
    sync = Synchroniser(PaperFilter())
    sync.set_robot_state(robot_at_rest(np.zeros(3), IDENTITY, 0))
    events = sorted(increments, key=lambda e: e[0])
    reference_ns = 0  # source time of the engagement's reference increment
    engaged = False
    out: list[np.ndarray] = []
    i = 0
    for at in sorted(at_ns):
        now = events[-1][0] if events else 0
        while i < len(events):
            recv, inc = events[i]
            if not engaged and recv > engage_recv_ns:
                sync.push_command(
                    Command(
                        session="offline",
                        seq=0,
                        source_ts_ns=engage_recv_ns,
                        kind=CommandKind.ENGAGE,
                    ),
                    engage_recv_ns,
                )
                sync.check()
                engaged = True
            sync.push_increment(inc, recv)
            sync.check()
            i += 1
            if engaged and not reference_ns:
                first = sync.control(recv)
                reference_ns = first.source_ts_ns if first is not None else 0
            if engaged and inc.source_ts_ns >= at:
                now = recv
                break
        target = sync.control(now)
        if not reference_ns or target is None:
            raise ValueError(
                "the offline paper filter never engaged: no increments around the engage"
            )
        wrist_moved = _interp(truth_t_ns, truth_p, target.source_ts_ns) - _interp(
            truth_t_ns, truth_p, reference_ns
        )
        out.append(np.asarray(target.position_m) - wrist_moved)
    return out


def _interp(t_ns: np.ndarray, p: np.ndarray, at_ns: int) -> np.ndarray:
    return np.array([np.interp(at_ns, t_ns, p[:, axis]) for axis in range(3)])
