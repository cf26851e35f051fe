"""Tracking accuracy between the operator's wrist path T_H and the robot's TCP path T_R.

Both are displacements from their values at the instant the robot engaged, in the robot base
frame (Σ_S is aligned with it by P1); T_H is multiplied by the mapping scale. T_R is compared with
T_H at the same instants (the robot's sample times), so the pipeline's lag counts as error, as it
does for the person operating the robot. Metrics are the paper's eq. (18)-(19), per axis.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import OperatorTruth, RobotState, RobotStatus
from teleop.bench.metrics import motion_delay_s, orientation_error_deg

AXES = ("x", "y", "z")


def rmse(error: np.ndarray) -> np.ndarray:
    """Eq. (18) per column: sqrt(mean((T_H - T_R)^2))."""
    return np.sqrt(np.mean(np.square(error), axis=0))


def mae(error: np.ndarray) -> np.ndarray:
    """Eq. (19) per column: mean(|T_H - T_R|)."""
    return np.mean(np.abs(error), axis=0)


@dataclass
class TrackingResult:
    """Aligned paths [m] on the robot's sample times [s from engage] and their per-axis metrics.

    The samples are those of the scored window (see :func:`align`); ``orientation_error_deg`` the
    TCP's orientation error against the hand's there (empty without orientations)."""

    t_s: np.ndarray
    human_m: np.ndarray  # T_H, (n, 3)
    robot_m: np.ndarray  # T_R, (n, 3)
    orientation_error_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    motion_delay_s: float = float("nan")
    not_following_s: float = 0.0
    #: share of the samples since engaging the robot reported each status code in
    #: (RobotStatus name: 0-1)
    status_share: dict[str, float] = field(default_factory=dict)

    @property
    def error_m(self) -> np.ndarray:
        return self.human_m - self.robot_m

    def metrics(self) -> dict:
        """Per axis S_RMSE and S_MAE [m]; the orientation RMSE [deg], motion-to-motion delay [ms]
        and the time the robot was not following [s]."""
        r, a = rmse(self.error_m), mae(self.error_m)
        out: dict = {
            axis: {"rmse_m": float(r[i]), "mae_m": float(a[i])} for i, axis in enumerate(AXES)
        }
        e = self.orientation_error_deg
        out["orientation_rmse_deg"] = float(np.sqrt(np.mean(e**2))) if len(e) else float("nan")
        out["motion_delay_ms"] = 1e3 * self.motion_delay_s
        out["not_following_s"] = float(self.not_following_s)
        return out

    def delay_s(self) -> float:
        """Motion-to-motion delay [s] (NaN if the wrist did not move)."""
        return self.motion_delay_s


def status_share(statuses, mask: np.ndarray) -> dict[str, float]:
    """Share of the samples with ``mask`` in each status
    (``statuses``: RobotStatus or names, per sample)."""
    counts = Counter(
        RobotStatus(s).name if not isinstance(s, str) else s for s, m in zip(statuses, mask) if m
    )
    total = sum(counts.values()) or 1
    return {name: n / total for name, n in sorted(counts.items())}


def align(
    truth_t_ns: np.ndarray,
    truth_p: np.ndarray,
    robot_t_ns: np.ndarray,
    robot_p: np.ndarray,
    engaged: np.ndarray,
    scale: float = 1.0,
    settle_s: float = 0.0,
    *,
    truth_q: np.ndarray | None = None,
    robot_q: np.ndarray | None = None,
    following: np.ndarray | None = None,
    window_ns: tuple[int, int] | None = None,
    statuses=None,
) -> TrackingResult:
    """Compare T_R with T_H at the robot's sample instants from the first engaged sample on.

    Every robot sample after the engage counts, whether or not the robot was following then
    (``following``: per sample, engaged with status OK; the window's time without it is
    ``not_following_s``). ``window_ns`` (truth clock): score only the drawn path, from its first
    sample to its last plus the motion-to-motion delay (measured on every sample after the
    engage); none: everything after the engage. ``settle_s`` skips the first seconds after
    engaging (none by default). ``truth_q``, ``robot_q`` (w x y z): the hand's and the TCP's
    orientations, for the orientation error. ``statuses`` (per robot sample): the result's
    ``status_share`` over every sample since the engage.
    """
    if not engaged.any():
        raise ValueError("the robot never engaged: no tracking to score")
    first = int(np.argmax(engaged))
    order = np.argsort(truth_t_ns)
    truth_t_ns, truth_p = truth_t_ns[order], truth_p[order]
    t0 = robot_t_ns[first]
    after = np.arange(len(robot_t_ns)) >= first
    after &= (robot_t_ns >= truth_t_ns[0]) & (robot_t_ns <= truth_t_ns[-1])
    after &= robot_t_ns >= t0 + int(settle_s * 1e9)
    t = robot_t_ns[after]
    human = np.column_stack([np.interp(t, truth_t_ns, truth_p[:, i]) for i in range(3)])
    human0 = np.array([np.interp(t0, truth_t_ns, truth_p[:, i]) for i in range(3)])
    human_m, robot_m = scale * (human - human0), robot_p[after] - robot_p[first]
    t_s = (t - t0) / 1e9
    delay = motion_delay_s(t_s, human_m, robot_m)
    keep = np.ones(len(t), dtype=bool)
    if window_ns is not None:
        lag_ns = int(1e9 * delay) if np.isfinite(delay) else 0
        keep = (t >= window_ns[0]) & (t <= window_ns[1] + lag_ns)
    not_following = 0.0
    if following is not None and keep.any():
        dt = np.diff(t_s, append=t_s[-1])
        not_following = float(np.sum(dt[keep & ~np.asarray(following)[after]]))
    errors = np.zeros(0)
    if truth_q is not None and robot_q is not None and keep.any():
        q = np.asarray(truth_q)[order]
        unique = np.concatenate([[True], np.diff(truth_t_ns) > 0])
        hand = Slerp(
            truth_t_ns[unique].astype(float), Rotation.from_quat(q[unique], scalar_first=True)
        )
        hand_q = hand(np.concatenate([[t0], t[keep]]).astype(float)).as_quat(scalar_first=True)
        tcp_q = np.concatenate([np.asarray(robot_q)[[first]], np.asarray(robot_q)[after][keep]])
        errors = orientation_error_deg(hand_q, tcp_q)[1:]
    return TrackingResult(
        t_s=t_s[keep],
        human_m=human_m[keep],
        robot_m=robot_m[keep],
        orientation_error_deg=errors,
        motion_delay_s=delay,
        not_following_s=not_following,
        status_share=status_share(statuses, after) if statuses is not None else {},
    )


class TrackRecorder:
    """Records OperatorTruth and RobotState from the bus (thread-safe) for scoring."""

    def __init__(self, bus: Bus, keys: SessionKeys, window_s: tuple[float, float] | None = None):
        """``window_s``: the drawn path's first and last instant [s from the truth's first sample,
        the operator's start] (see :func:`align`)."""
        self._lock = threading.Lock()
        self.window_s = window_s
        self._truth: list[tuple[int, tuple, tuple]] = []
        self._robot: list[tuple[int, tuple, tuple, bool, bool, int]] = []
        bus.subscribe(keys.operator_truth, OperatorTruth, self._on_truth)
        bus.subscribe(keys.robot_state, RobotState, self._on_state)

    def _on_truth(self, msg: OperatorTruth, _key: str) -> None:
        with self._lock:
            self._truth.append((msg.source_ts_ns, msg.wrist_position_m, msg.forearm_quaternion))

    def _on_state(self, msg: RobotState, _key: str) -> None:
        with self._lock:
            self._robot.append(
                (
                    msg.measured_ts_ns,
                    msg.ee_position_m,
                    msg.ee_quaternion,
                    msg.engaged,
                    msg.engaged and msg.status is RobotStatus.OK,
                    msg.status,
                )
            )

    @property
    def counts(self) -> tuple[int, int]:
        with self._lock:
            return len(self._truth), len(self._robot)

    def result(self, scale: float = 1.0, settle_s: float = 0.0) -> TrackingResult:
        with self._lock:
            truth, robot = list(self._truth), list(self._robot)
        if len(truth) < 2 or len(robot) < 2:
            raise ValueError(
                f"not enough data to score: {len(truth)} truth, {len(robot)} robot samples"
            )
        truth_t = np.array([r[0] for r in truth], dtype=np.int64)
        window = None
        if self.window_s is not None:
            start = int(truth_t.min())
            window = (start + int(self.window_s[0] * 1e9), start + int(self.window_s[1] * 1e9))
        return align(
            truth_t,
            np.array([r[1] for r in truth]),
            np.array([r[0] for r in robot], dtype=np.int64),
            np.array([r[1] for r in robot]),
            np.array([r[3] for r in robot], dtype=bool),
            scale=scale,
            settle_s=settle_s,
            truth_q=np.array([r[2] for r in truth]),
            robot_q=np.array([r[2] for r in robot]),
            following=np.array([r[4] for r in robot], dtype=bool),
            window_ns=window,
            statuses=[r[5] for r in robot],
        )
