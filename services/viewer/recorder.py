"""Turns bus messages into batched rerun logs (no zenoh here; the node feeds it).

Messages arrive on zenoh threads at up to 1 kHz; logging each one with ``rr.log`` would be slow
and memory-hungry, so they are buffered and flushed as columns (``rr.send_columns``) a few
times per second, from the viewer's own thread.
"""

from __future__ import annotations

import threading
from collections import defaultdict

import numpy as np
import rerun as rr

from schemas.keys import SessionKeys
from schemas.messages import (
    ArmIncrement,
    Command,
    CounterKind,
    EmgFrame,
    GripState,
    OperatorTruth,
    RobotState,
    RobotStatus,
    RobotTarget,
    ServiceStats,
    TaskState,
)
from schemas.status import FAULTS, is_fault_status
from services.viewer import layout, task_scene
from services.viewer.robot_model import RobotModel

#: Maximum points kept in a 3D trail (older ones fall off) — 60 s at 100 Hz.
TRAIL_POINTS = 6000


class ViewerRecorder:
    """Buffers messages and writes them to the active rerun recording on ``flush()``.

    The operator's wrist trail is drawn in the robot base frame, anchored where the robot's TCP
    was when it engaged: ``tcp_0 + scale · (p_SW − p_SW,0)``, so the two trails overlay.
    """

    def __init__(self, scale: float = 1.0):
        self.scale = scale
        self._lock = threading.Lock()
        self._series: dict[str, tuple[list[int], list[float]]] = defaultdict(lambda: ([], []))
        self._robot_trail: list[tuple[float, float, float]] = []
        self._wrist_trail: list[np.ndarray] = []
        self._latest_wrist: np.ndarray | None = None
        self._anchor: tuple[np.ndarray, np.ndarray] | None = None  # (tcp_0, p_sw_0)
        self._engaged = False
        self._last_state: RobotState | None = None
        self._dirty = False
        self._task: TaskState | None = None  # newest, not yet logged
        self._task_logged: tuple | None = (
            None  # (task, seed, outcome, steps) of the last verdict logged
        )
        self._health: list[
            tuple[int, str, str]
        ] = []  # (time [ns], text, rerun level), not yet logged
        self._fault_totals: dict[tuple[str, str], int] = {}  # (service, counter) -> last total seen
        self._status: RobotStatus | None = None
        self._service_status: dict[str, str] = {}  # service -> status code last reported

    # -- message handlers (zenoh threads) -------------------------------------------------------
    def _scalar(self, path: str, t_ns: int, value: float) -> None:
        ts, vs = self._series[path]
        ts.append(t_ns)
        vs.append(value)

    def _latency(self, hop: str, msg) -> None:
        if msg.publish_ts_ns and msg.source_ts_ns:
            self._scalar(
                f"{layout.LATENCY}/{hop}",
                msg.publish_ts_ns,
                (msg.publish_ts_ns - msg.source_ts_ns) / 1e6,
            )

    def on_emg(self, msg: EmgFrame, _key: str = "") -> None:
        period_ns = int(1e9 / msg.sample_rate_hz)
        n = len(msg.samples)
        with self._lock:
            for j, sample in enumerate(msg.samples):
                t = msg.source_ts_ns - (n - 1 - j) * period_ns
                for ch, value in enumerate(sample):
                    self._scalar(f"{layout.EMG}/ch{ch + 1}", t, float(value))

    def on_grip(self, msg: GripState, _key: str = "") -> None:
        with self._lock:
            self._scalar(f"{layout.GRIP}/probability", msg.source_ts_ns, msg.probability)
            self._scalar(f"{layout.GRIP}/closed", msg.source_ts_ns, float(msg.closed))
            self._latency("emg_to_grip", msg)

    def on_increment(self, msg: ArmIncrement, _key: str = "") -> None:
        with self._lock:
            self._latency("sensor_to_increment", msg)

    def on_target(self, msg: RobotTarget, _key: str = "") -> None:
        if msg.seq % 10:  # 1 kHz is more than a plot needs
            return
        with self._lock:
            self._latency("sensor_to_target", msg)

    def on_truth(self, msg: OperatorTruth, _key: str = "") -> None:
        p = np.asarray(msg.wrist_position_m)
        with self._lock:
            self._latest_wrist = p
            if self._anchor is not None:
                tcp0, p0 = self._anchor
                self._wrist_trail.append(tcp0 + self.scale * (p - p0))
                del self._wrist_trail[:-TRAIL_POINTS]
                self._dirty = True

    def on_state(self, msg: RobotState, _key: str = "") -> None:
        with self._lock:
            if msg.engaged and not self._engaged and self._latest_wrist is not None:
                self._anchor = (np.asarray(msg.ee_position_m), self._latest_wrist.copy())
                self._wrist_trail.clear()
                self._robot_trail.clear()
            self._engaged = msg.engaged
            self._robot_trail.append(msg.ee_position_m)
            del self._robot_trail[:-TRAIL_POINTS]
            self._scalar(f"{layout.STATUS}/code", msg.measured_ts_ns, float(int(msg.status)))
            if msg.status != self._status:
                self._log_status_change(msg)
            self._latency("sensor_to_robot_state", msg)
            self._last_state = msg
            self._dirty = True

    def _log_status_change(self, msg: RobotState) -> None:
        """Entering or leaving a fault status is logged; limits
        (speed, workspace, ...) are plotted only."""
        before, self._status = self._status, msg.status
        if msg.status in FAULTS:
            self._health.append(
                (msg.measured_ts_ns, f"robot: {msg.status.name}", rr.TextLogLevel.WARN)
            )
        elif before in FAULTS:
            self._health.append(
                (
                    msg.measured_ts_ns,
                    f"robot: {before.name} over, now {msg.status.name}",
                    rr.TextLogLevel.INFO,
                )
            )

    def on_command(self, msg: Command, _key: str = "") -> None:
        """Clutch and operator commands in the health log, with who gave them (the script, the
        EMG gesture ``emg-clutch``, the ``pedal`` key, ``teleop engage``...)."""
        with self._lock:
            self._health.append(
                (
                    msg.source_ts_ns,
                    f"clutch: {msg.kind.value} from {msg.issuer}",
                    rr.TextLogLevel.INFO,
                )
            )

    def on_stats(self, msg: ServiceStats, _key: str = "") -> None:
        """A line for every counter declared a fault that grew since the service's last report, and
        for a service's fault status entered and left (the robot's come from its RobotState)."""
        prefix = SessionKeys(msg.session).prefix + "/"  # per-key bus counters name whole keys
        with self._lock:
            before, self._service_status[msg.service] = (
                self._service_status.get(msg.service, ""),
                msg.status,
            )
            if msg.service != "robot" and msg.status != before:
                if is_fault_status(msg.service, msg.status):
                    self._health.append(
                        (msg.source_ts_ns, f"{msg.service}: {msg.status}", rr.TextLogLevel.WARN)
                    )
                elif is_fault_status(msg.service, before):
                    self._health.append(
                        (
                            msg.source_ts_ns,
                            f"{msg.service}: {before} over, now {msg.status}",
                            rr.TextLogLevel.INFO,
                        )
                    )
            for name, total in msg.counters.items():
                if msg.counter_kinds.get(name) is not CounterKind.FAULT:
                    continue
                before = self._fault_totals.get((msg.service, name), 0)
                self._fault_totals[(msg.service, name)] = (
                    total  # lower: the service restarted, counts anew
                )
                if total > before:
                    self._health.append(
                        (
                            msg.source_ts_ns,
                            f"{msg.service}: {name.replace(prefix, '')} "
                            f"+{total - before} (total {total})",
                            rr.TextLogLevel.WARN,
                        )
                    )

    def on_task(self, msg: TaskState, _key: str = "") -> None:
        with self._lock:
            self._task = msg

    # -- output (viewer thread) -----------------------------------------------------------------
    def flush(self, robot: RobotModel | None = None) -> None:
        """Send buffered series as columns and the latest trails; pose the robot model if given."""
        with self._lock:
            series = {k: v for k, v in self._series.items() if v[0]}
            self._series = defaultdict(lambda: ([], []))
            dirty, self._dirty = self._dirty, False
            robot_trail = list(self._robot_trail) if dirty else []
            wrist_trail = list(self._wrist_trail) if dirty else []
            state = self._last_state
            task, self._task = self._task, None
            health, self._health = self._health, []
        if task is not None:
            self._flush_task(task)
        for t_ns, text, level in health:
            rr.set_time(layout.TIMELINE, timestamp=t_ns / 1e9)
            rr.log(layout.HEALTH, rr.TextLog(text, level=level))
        for path, (ts, vs) in series.items():
            rr.send_columns(
                path,
                indexes=[rr.TimeColumn(layout.TIMELINE, timestamp=np.asarray(ts) / 1e9)],
                columns=rr.Scalars.columns(scalars=vs),
            )
        if not dirty or state is None:
            return
        rr.set_time(layout.TIMELINE, timestamp=state.measured_ts_ns / 1e9)
        rr.log(
            layout.ROBOT_TCP, rr.Points3D([state.ee_position_m], radii=0.01, colors=[[230, 80, 40]])
        )
        if len(robot_trail) > 1:
            rr.log(
                layout.ROBOT_TCP_TRAIL,
                rr.LineStrips3D([robot_trail], radii=0.002, colors=[[230, 80, 40]]),
            )
        if len(wrist_trail) > 1:
            rr.log(
                layout.OPERATOR_WRIST_TRAIL,
                rr.LineStrips3D([np.asarray(wrist_trail)], radii=0.002, colors=[[40, 140, 230]]),
            )
        if robot is not None:
            robot.log_pose(state.joint_positions_rad, state.gripper_width_m)

    def _flush_task(self, task: TaskState) -> None:
        rr.set_time(layout.TIMELINE, timestamp=task.source_ts_ns / 1e9)
        logged = self._task_logged
        if logged is None or logged[:2] != (task.task, task.scene_seed):
            task_scene.log_scene(task.task, task.scene_seed)
        if logged != (task.task, task.scene_seed, task.outcome, task.steps_done):
            task_scene.log_verdict(task)
            self._task_logged = (task.task, task.scene_seed, task.outcome, task.steps_done)
        task_scene.log_object(task)
