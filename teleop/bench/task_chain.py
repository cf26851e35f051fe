"""A task trial with the closed-loop operator, in virtual time, without processes or network.

    person (sim.human) ─▶ bands + EMG (virtual operator, sensor + Bluetooth model) ─▶ kinematics ─┐
          ▲              or stylus (sim.haptic: tremor, encoders, clutch) ───────────────▶ sync ◀─┤
          │                    recorded EMG ─▶ emg detector (stream-calibrated) ──────────────────┘
          │                                                                                 │
          └──────────────── the scene, seen late (visual delay) and noisily ◀── robot (MuJoCo) ◀┘

The services' own logic, stepped together at 1 kHz of simulated time as in
``teleop.bench.offline_chain`` (every bus hop costs ``hop_ms``; the sync checks every 4th tick;
the robot reports its state at 100 Hz): the kinematics pipeline, the emg service's stream
calibration, model training and GraspStream, the Synchroniser with its filter, the RobotCore with
the task's scene and the task's success detector (the robot node's, on the same MuJoCo data).
The person sees the scene at 100 Hz. What the process run adds (a loaded machine's scheduling,
lost messages) is absent: a trial is deterministic given its seed and never stalls, so there are
no host-stall retries here (``retries`` is 0). A person needs the robot's feedback, so the
closed-loop operator runs here only; ``--operator scripted`` runs the open-loop plan through the
processes as before.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from common.increments import ArmIncrementValue, IncrementTracker
from common.panda import load_pinocchio_arm
from common.task_layout import CUBE, TASKS, TIME_LIMIT_S
from schemas.messages import ArmIncrement, Command, CommandKind, GripState, TaskOutcome
from services.emg import (
    GraspStream,
    ModelError,
    StreamCalibrator,
    detector_config,
    parse_plan,
    sample_times_ns,
    train,
)
from services.kinematics import KinematicsPipeline
from services.robot import RobotCore, make_monitor, scene
from services.sync import Synchroniser, make_smoother
from sim.human import OperatorParams, View
from sim.person import person
from sim.script import ENGAGE_TIMES_S, PATH_START_S
from teleop.bench.virtual_bus import STATE_EVERY_TICKS, VirtualBus
from teleop.up import DEMO_EMG_CALIBRATION, shoulder_rise_m_per_deg

TICK_NS = 1_000_000
SESSION = "tasks"
#: The person's hand is simulated this far ahead of the scene they see [s] (the virtual
#: operator's block and look-ahead, 100 + 20 ms); less than the shortest visual delay.
LOOKAHEAD_S = 0.125
#: The robot is simulated from this long before the first engage [s]: until then nothing can move
#: it (the operator calibrates), and its physics is most of a tick's cost.
ROBOT_WARMUP_S = 0.5
#: The emg service's detector as ``teleop up`` starts it.
EMG_DETECTOR = "robust"


@dataclass
class Trace:
    """What a plot of the trial needs: the TCP at 100 Hz and the person's submovements."""

    t_s: list[float] = field(default_factory=list)  # path time [s]
    tcp_m: list[np.ndarray] = field(default_factory=list)
    strokes: list = field(default_factory=list)  # sim.human.Submovement
    grip_changes: list = field(default_factory=list)


@dataclass
class ChainResult:
    success: bool
    completion_time_s: float | None
    detail: str
    failure: str | None  # missed_grasp, drop, collision, tilt, timeout (None on success)
    joint_limit_margin_rad: float
    grasp_attempts: int
    indexings: int
    submovements: int
    wall_s: float
    trace: Trace


def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper position limits of the Panda's arm joints [rad] (Pinocchio's model)."""
    model = load_pinocchio_arm()
    return np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)


def joint_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Smallest distance of any joint to its limits [rad] (< 0: exceeded)."""
    return float(np.min(np.minimum(q - lower, upper - q)))


def _yaw(quaternion_wxyz, axis: int) -> float:
    """Yaw about the vertical of a body axis (0 x, 1 y) from its (w, x, y, z) orientation."""
    m = Rotation.from_quat(quaternion_wxyz, scalar_first=True).as_matrix()
    return float(np.arctan2(m[1, axis], m[0, axis]))


def classify(
    task: str, outcome: TaskOutcome, detail: str, monitor, data: mujoco.MjData, attempts: int
) -> str | None:
    """The kind of a failure: collision, drop, tilt, missed_grasp or timeout (None: success)."""
    if outcome is TaskOutcome.SUCCESS:
        return None
    if detail.startswith("contact"):
        return "collision"
    if "fell" in detail:
        return "drop"
    if task == "pick_and_place" and monitor.lifted:
        distance, tilt = monitor.placement_error(data)
        if distance <= monitor.layout.tolerance_m and tilt > monitor.layout.max_tilt_deg:
            return "tilt"
    if task != "free_motion":
        if not monitor.lifted and attempts > 0:
            return "missed_grasp"
        if monitor.lifted and not monitor.fingers_touch_cube(data):
            return "drop"
    return "timeout"


class _Emg:
    """The emg service's logic: stream calibration (rest 2.5 s, fist 2 s), training, decisions."""

    def __init__(self) -> None:
        self.calibrator = StreamCalibrator(parse_plan(DEMO_EMG_CALIBRATION), 200.0, 8)
        self.stream = GraspStream(8)
        self.seq = 0

    def push(self, samples: np.ndarray, source_ts_ns: int, rate_hz: float) -> list[GripState]:
        samples = np.asarray(samples, dtype=np.float64)
        if not self.calibrator.done:
            self.calibrator.push(samples)
            if self.calibrator.done:
                try:
                    self.stream.set_model(
                        train(
                            [self.calibrator.segment()],
                            detector_config(EMG_DETECTOR),
                            sources=["stream calibration"],
                        )
                    )
                except (
                    ModelError
                ):  # as the service: no model, no decisions (the gripper stays open)
                    pass
        out = []
        for d in self.stream.push(samples, sample_times_ns(source_ts_ns, len(samples), rate_hz)):
            out.append(
                GripState(
                    session=SESSION,
                    seq=self.seq,
                    source_ts_ns=d.source_ts_ns,
                    probability=min(1.0, max(0.0, d.probability)),
                    closed=d.closed,
                )
            )
            self.seq += 1
        return out


def run_closed_loop(
    task: str,
    interface: str,
    seed: int,
    filter: str = "best",
    profile: str = "paper",
    params: OperatorParams = OperatorParams(),
    time_limit_s: float = TIME_LIMIT_S,
    hop_ms: float = 1.0,
) -> ChainResult:
    """Trial ``seed`` of ``task`` with the person on ``interface``;
    stops at the detector's verdict."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}")
    wall = time.monotonic()
    t0 = 1_700_000_000_000_000_000
    now = [t0]
    device, operator = person(task, interface, seed, profile, params, clock=lambda: now[0])
    armband = interface == "armband"
    scale = operator.hand.scale
    scene_fn, task_layout = scene(task, seed)
    robot = RobotCore(scene=scene_fn)
    monitor = make_monitor(robot.sim.model, task_layout, time_limit_s=time_limit_s)
    data = robot.sim.data
    cube_body = robot.sim.model.body(CUBE).id if task != "free_motion" else None
    sync = Synchroniser(make_smoother(filter, scale=scale, stylus=not armband))
    kinematics = (
        KinematicsPipeline(shoulder_rise_m_per_deg=shoulder_rise_m_per_deg(filter))
        if armband
        else None
    )
    tracker = IncrementTracker()
    emg = _Emg() if armband else None
    lower, upper = joint_limits()
    bus = VirtualBus(sync, robot, SESSION, hop_ms)
    seq = {"inc": 0, "grip": 0}
    clutch_sent = 0
    trace = Trace()
    margin = np.inf
    progress = None
    device.connect()

    def increment(inc: ArmIncrementValue) -> ArmIncrement:
        msg = inc.message(SESSION, seq["inc"])
        seq["inc"] += 1
        return msg

    def command(kind: CommandKind, t: int) -> None:
        sync.push_command(
            Command(session=SESSION, seq=0, source_ts_ns=t, kind=kind, issuer="person"), t
        )
        robot.command(kind)

    robot_from_ns = t0 + int((ENGAGE_TIMES_S[0] - ROBOT_WARMUP_S) * 1e9)
    total_ticks = int((PATH_START_S + time_limit_s + 2.0) * 1e9 / TICK_NS)
    for tick in range(total_ticks):
        now[0] += TICK_NS
        t = now[0]
        reading = device.read()
        for sample in reading.imu:
            for inc in kinematics.add_sample(sample.band, sample.source_ts_ns, sample.quaternion):
                bus.send(t, "increment", increment(inc))
        for chunk in reading.emg:
            for grip in emg.push(chunk.samples, chunk.source_ts_ns, chunk.sample_rate_hz):
                bus.send(t, "grip", grip)
        for pose in reading.poses:
            bus.send(
                t,
                "increment",
                increment(tracker.update(pose.source_ts_ns, pose.position_m, pose.quaternion)),
            )
        for g in reading.grips:
            bus.send(
                t,
                "grip",
                GripState(
                    session=SESSION,
                    seq=seq["grip"],
                    source_ts_ns=g.source_ts_ns,
                    probability=float(g.closed),
                    closed=g.closed,
                ),
            )
            seq["grip"] += 1
        for c in reading.commands:
            command(c.kind, t)
        path_t = (t - t0) / 1e9 - PATH_START_S
        while (
            clutch_sent < len(operator.path.clutch)
            and operator.path.clutch[clutch_sent][0] <= path_t
        ):
            command(
                CommandKind.ENGAGE
                if operator.path.clutch[clutch_sent][1]
                else CommandKind.DISENGAGE,
                t,
            )
            clutch_sent += 1
        bus.tick(tick, t)
        if t >= robot_from_ns:  # before, nothing moves the robot (it holds its home pose)
            robot.tick(t / 1e9)
            monitor.step(data)
        if tick % STATE_EVERY_TICKS:
            continue
        margin = min(margin, joint_margin(robot.sim.q_arm, lower, upper))
        engaged = bool(robot.last_output and robot.last_output.engaged)
        progress = monitor.update(data, engaged)
        if progress.final:
            break
        if path_t >= 0.0:
            tcp = robot.sim.tcp_position.copy()
            cube = (
                (data.xpos[cube_body].copy(), _yaw(data.xquat[cube_body], 0))
                if cube_body is not None
                else (None, None)
            )
            operator.see(
                View(
                    path_t, tcp, _yaw(robot.sim.tcp_quaternion, 1), robot.sim.gripper_width_m, *cube
                )
            )
            operator.think(path_t + LOOKAHEAD_S)
            trace.t_s.append(path_t)
            trace.tcp_m.append(tcp)
    trace.strokes, trace.grip_changes = (
        list(operator.path.strokes),
        list(operator.path.grip_changes),
    )
    outcome = progress.outcome if progress is not None else TaskOutcome.FAILURE
    detail = progress.detail if progress is not None else "no verdict"
    if progress is not None and not progress.final:
        outcome, detail = TaskOutcome.FAILURE, f"time-out ({detail})"
    success = outcome is TaskOutcome.SUCCESS
    return ChainResult(
        success,
        progress.completion_time_s if success else None,
        detail,
        classify(task, outcome, detail, monitor, data, operator.grasp_attempts),
        margin,
        operator.grasp_attempts,
        operator.indexings,
        len(operator.path.strokes),
        time.monotonic() - wall,
        trace,
    )
