"""Tracking accuracy between the operator's wrist path T_H and the robot's TCP path T_R.

Both are displacements from their values at the instant the robot engaged, in the robot base
frame (Σ_S is aligned with it by P1); T_H is multiplied by the mapping scale. T_R is compared with
T_H at the same instants (the robot's sample times), so the pipeline's lag counts as error, as it
does for the person operating the robot. Metrics are the paper's eq. (18)-(19), per axis.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import OperatorTruth, RobotState

AXES = ("x", "y", "z")


def rmse(error: np.ndarray) -> np.ndarray:
    """Eq. (18) per column: sqrt(mean((T_H - T_R)^2))."""
    return np.sqrt(np.mean(np.square(error), axis=0))


def mae(error: np.ndarray) -> np.ndarray:
    """Eq. (19) per column: mean(|T_H - T_R|)."""
    return np.mean(np.abs(error), axis=0)


@dataclass
class TrackingResult:
    """Aligned paths [m] on the robot's sample times [s from engage] and their per-axis metrics."""

    t_s: np.ndarray
    human_m: np.ndarray  # T_H, (n, 3)
    robot_m: np.ndarray  # T_R, (n, 3)

    @property
    def error_m(self) -> np.ndarray:
        return self.human_m - self.robot_m

    def metrics(self) -> dict[str, dict[str, float]]:
        r, a = rmse(self.error_m), mae(self.error_m)
        return {axis: {"rmse_m": float(r[i]), "mae_m": float(a[i])} for i, axis in enumerate(AXES)}


def align(truth_t_ns: np.ndarray, truth_p: np.ndarray, robot_t_ns: np.ndarray, robot_p: np.ndarray,
          engaged: np.ndarray, scale: float = 1.0, settle_s: float = 0.0) -> TrackingResult:
    """Compare T_R with T_H at the robot's sample instants from the first engaged sample on.

    ``settle_s`` skips the first seconds after engaging (none by default).
    """
    if not engaged.any():
        raise ValueError("the robot never engaged: no tracking to score")
    first = int(np.argmax(engaged))
    order = np.argsort(truth_t_ns)
    truth_t_ns, truth_p = truth_t_ns[order], truth_p[order]
    t0 = robot_t_ns[first]
    keep = (np.arange(len(robot_t_ns)) >= first) & engaged
    keep &= (robot_t_ns >= truth_t_ns[0]) & (robot_t_ns <= truth_t_ns[-1])
    keep &= robot_t_ns >= t0 + int(settle_s * 1e9)
    t = robot_t_ns[keep]
    human = np.column_stack([np.interp(t, truth_t_ns, truth_p[:, i]) for i in range(3)])
    human0 = np.array([np.interp(t0, truth_t_ns, truth_p[:, i]) for i in range(3)])
    return TrackingResult(
        t_s=(t - t0) / 1e9,
        human_m=scale * (human - human0),
        robot_m=robot_p[keep] - robot_p[first],
    )


class TrackRecorder:
    """Records OperatorTruth and RobotState from the bus (thread-safe) for scoring."""

    def __init__(self, bus: Bus, keys: SessionKeys):
        self._lock = threading.Lock()
        self._truth: list[tuple[int, tuple[float, float, float]]] = []
        self._robot: list[tuple[int, tuple[float, float, float], bool]] = []
        bus.subscribe(keys.operator_truth, OperatorTruth, self._on_truth)
        bus.subscribe(keys.robot_state, RobotState, self._on_state)

    def _on_truth(self, msg: OperatorTruth, _key: str) -> None:
        with self._lock:
            self._truth.append((msg.source_ts_ns, msg.wrist_position_m))

    def _on_state(self, msg: RobotState, _key: str) -> None:
        with self._lock:
            self._robot.append((msg.measured_ts_ns, msg.ee_position_m, msg.engaged))

    @property
    def counts(self) -> tuple[int, int]:
        with self._lock:
            return len(self._truth), len(self._robot)

    def result(self, scale: float = 1.0, settle_s: float = 0.0) -> TrackingResult:
        with self._lock:
            truth, robot = list(self._truth), list(self._robot)
        if len(truth) < 2 or len(robot) < 2:
            raise ValueError(f"not enough data to score: {len(truth)} truth, {len(robot)} robot samples")
        return align(
            np.array([t for t, _ in truth], dtype=np.int64), np.array([p for _, p in truth]),
            np.array([t for t, _, _ in robot], dtype=np.int64), np.array([p for _, p, _ in robot]),
            np.array([e for _, _, e in robot], dtype=bool), scale=scale, settle_s=settle_s,
        )
