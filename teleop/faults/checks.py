"""The fault bench's measurements, on recorded arrays (no I/O).

Offsets follow teleop.tracking: T_H and T_R are displacements since the robot engaged (T_H
interpolated at the robot's sample times), and the offset at rest is their difference averaged
over a short window at the end of a hold, when a robot that tracks without offset has caught up.
"""

from __future__ import annotations

import numpy as np

from schemas.messages import ArmIncrement, Command, CommandKind, RobotState, RobotStatus
from services.sync.filters.paper import PaperFilter
from services.sync.synchroniser import Synchroniser
from teleop.faults.probe import RobotSamples
from teleop.tracking import align

#: Averaging window of an offset at rest [s].
REST_WINDOW_S = 0.2


def split_by_process(samples: RobotSamples) -> list[RobotSamples]:
    """One run of samples per robot process (its seq restarts at 0 when it is restarted)."""
    if not len(samples):
        return []
    cuts = np.flatnonzero(np.diff(samples.seq) < 0) + 1
    bounds = [0, *cuts.tolist(), len(samples)]
    return [RobotSamples(*(a[i:j] for a in (samples.t_ns, samples.p_m, samples.status, samples.engaged, samples.seq)))
            for i, j in zip(bounds[:-1], bounds[1:])]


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


def offset_at_rest_m(truth_t_ns: np.ndarray, truth_p: np.ndarray, robot: RobotSamples, engage_ns: int,
                     at_ns: int, window_s: float = REST_WINDOW_S) -> np.ndarray:
    """Mean T_R − T_H [m] over ``window_s`` before ``at_ns``, both zero at the first engaged
    robot sample at or after ``engage_ns``."""
    span = robot.between(engage_ns, at_ns)
    result = align(truth_t_ns, truth_p, span.t_ns, span.p_m, span.engaged)
    t0_ns = span.t_ns[int(np.argmax(span.engaged))]
    rest = result.t_s >= (at_ns - t0_ns) / 1e9 - window_s
    if not rest.any():
        raise ValueError(f"no engaged robot sample in the {window_s:g} s before {at_ns} (robot samples up to "
                         f"{int(robot.t_ns[-1]) if len(robot) else None}, truth up to {int(truth_t_ns[-1])}, "
                         f"engaged {int(span.engaged.sum())} of {len(span)} since the engage)")
    return -result.error_m[rest].mean(axis=0)


def tracking_rmse_m(truth_t_ns: np.ndarray, truth_p: np.ndarray, robot: RobotSamples, engage_ns: int,
                    end_ns: int) -> float:
    """3-D RMS of T_R − T_H [m] from the engage to ``end_ns`` (lag counts as error)."""
    span = robot.between(engage_ns, end_ns)
    result = align(truth_t_ns, truth_p, span.t_ns, span.p_m, span.engaged)
    return float(np.sqrt(np.mean(np.sum(result.error_m**2, axis=1))))


def paper_filter_offsets_m(increments: list[tuple[int, ArmIncrement]], engage_recv_ns: int,
                           truth_t_ns: np.ndarray, truth_p: np.ndarray, at_ns: list[int]) -> list[np.ndarray]:
    """What the paper's filter (pure increments, eq. 12-17) makes of the increments the bench
    received: its target's displacement minus the wrist's at each ``at_ns`` [m].

    The real Synchroniser with the PaperFilter, fed in arrival order (so lost, duplicated and
    reordered increments are handled exactly as the sync service would), engaged at
    ``engage_recv_ns``; the wrist's displacement counts from the source time of the increment
    the engage referenced.
    """
    sync = Synchroniser(PaperFilter())
    sync.set_robot_state(RobotState(session="offline", seq=0, source_ts_ns=0, measured_ts_ns=0,
                                    joint_positions_rad=[0.0], ee_position_m=(0.0, 0.0, 0.0),
                                    ee_quaternion=(1.0, 0.0, 0.0, 0.0), gripper_width_m=0.0,
                                    status=RobotStatus.OK, engaged=False))
    events = sorted(increments, key=lambda e: e[0])
    reference: ArmIncrement | None = None
    engaged = False
    out: list[np.ndarray] = []
    pending = sorted(at_ns)
    i = 0
    for now in pending:
        while i < len(events) and events[i][0] <= now:
            recv, inc = events[i]
            if not engaged and recv > engage_recv_ns:
                sync.push_command(Command(session="offline", seq=0, source_ts_ns=engage_recv_ns,
                                          kind=CommandKind.ENGAGE), engage_recv_ns)
                sync.check()
                engaged = True
            if not engaged:
                reference = inc
            sync.push_increment(inc, recv)
            sync.check()
            i += 1
        target = sync.control(now)
        if not engaged or reference is None or target is None:
            raise ValueError("the offline paper filter never engaged: no increments around the engage")
        wrist_moved = _interp(truth_t_ns, truth_p, now) - _interp(truth_t_ns, truth_p, reference.source_ts_ns)
        out.append(np.asarray(target.position_m) - wrist_moved)
    return out


def _interp(t_ns: np.ndarray, p: np.ndarray, at_ns: int) -> np.ndarray:
    return np.array([np.interp(at_ns, t_ns, p[:, axis]) for axis in range(3)])
