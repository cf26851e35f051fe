"""Zenoh adapter of the robot bridge: RobotTarget and Command in, RobotState out.

Threads: the 1 kHz control thread takes the targets that arrived from a polled subscription
(``Bus.polled``: no Python runs per arrival on a zenoh thread, so nothing contends with the loop
for the GIL at 1 kHz), checks and converts each, and runs
:class:`~services.robot.core.RobotCore` (governor -> IK -> PD -> MuJoCo step) in real time; it
never logs or publishes. A zenoh callback queues commands; a state thread asks the loop for a
snapshot at ``state_publish_hz``, publishes the RobotState and logs status changes; dropped
targets are logged by the stats thread (``Bus.warn_later``).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path
from typing import Annotated

import typer
import zenoh

from common.cli import DEFAULT, SessionOpt
from common.counters import Counters
from common.params import load_params
from common.percentiles import PercentileWindow
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.messages import Command, CommandKind, RobotStatus, RobotTarget
from services.robot.backends import BACKENDS, make_backend
from services.robot.core import RobotCore, RobotSnapshot
from services.robot.ik import UnreachablePose
from services.robot.limit_profiles import PROFILES
from services.robot.params import CONTROL_PERIOD_S, RobotParams
from services.robot.safety import TargetStream, goal_from_target
from services.robot.scenes import BUILDERS as SCENES
from services.robot.scenes import scene as task_scene
from services.robot.tasks.report import TaskReporter

CONTROL_LOOP = "robot"
#: How long the state thread waits for the control loop to hand over a snapshot [s].
SNAPSHOT_WAIT_S = 0.1
#: Targets the polled subscription holds between two ticks. The ring overwrites the oldest when
#: full, uncounted: a link that stalls (a big payload ahead of them) then delivers a burst of
#: 1 kHz targets at once, and 16 would lose some, with any bad or out-of-order ones among them
#: that must be counted (issue 7). 256 = a quarter second of targets.
TARGET_QUEUE = 256
#: The node's counters, and the target stream's (``targets_dropped_<reason>``: safety.TargetStream).
COUNTERS = Counters(
    fault=["targets_rejected", "targets_dropped_*", "robot_faults", "gripper_errors"],
    count=["targets_used", "commands", "status_changes", "ticks"],
)


class RobotNode:
    """Runs the control loop and the state publisher of one arm
    (a backend: services/robot/backends)."""

    def __init__(
        self,
        ctx: ServiceContext,
        params: RobotParams,
        scene: str | None = None,
        scene_seed: int = 0,
        backend: str = "mujoco",
        robot_ip: str | None = None,
        allow_non_realtime: bool = False,
    ):
        self.ctx = ctx
        self.params = params
        scene_fn, layout = task_scene(scene, scene_seed) if scene else (None, None)
        self.backend = make_backend(backend, params, scene_fn, robot_ip, allow_non_realtime)
        ctx.log.info("backend %s%s", backend, f" at {robot_ip}" if robot_ip else "")
        self.core = RobotCore(params, backend=self.backend)
        self.core.governor.require_fresh_engage()  # this process may be a restarted one
        self._stream = TargetStream(params)
        # the task's success detector, if the scene poses one (TaskState on teleop/<s>/task)
        self.task = TaskReporter(ctx, self.core.sim.model, layout, scene_seed) if layout else None
        self._commands: deque[CommandKind] = deque()
        self._snapshot_wanted = threading.Event()
        self._snapshot_ready = threading.Event()
        self._snapshot: RobotSnapshot | None = None
        self._snapshot_applied: tuple[int, int] = (-1, 0)  # self._applied at the snapshot's tick
        self._ik_us = PercentileWindow()
        self._tick_us = PercentileWindow()
        self._counts = {
            "targets_used": 0,
            "targets_rejected": 0,
            "commands": 0,
            "status_changes": 0,
            "ticks": 0,
        }
        self._pub = ctx.bus.publisher(ctx.keys.robot_state)
        self._seq = 0
        self._applied: tuple[int, int] = (
            -1,
            0,
        )  # newest target's source_ts_ns, when first used [ns]
        start = self.core.snapshot()
        ctx.log.info(
            "start pose: q = %s rad, tcp = %s m (base frame)",
            [round(float(v), 3) for v in start.joint_positions_rad],
            [round(float(v), 4) for v in start.tcp_position_m],
        )
        self._targets = ctx.bus.polled(ctx.keys.robot_target, RobotTarget, capacity=TARGET_QUEUE)
        ctx.bus.subscribe(ctx.keys.command, Command, self._on_command)
        ctx.add_counters(
            lambda: {**self._counts, **self._stream.counters(), **self._backend_counters()},
            COUNTERS,
        )
        ctx.report_status(
            lambda: self._snapshot.status if self._snapshot is not None else RobotStatus.NOT_ENGAGED
        )
        ctx.add_timing("ik", self._ik_us)
        ctx.add_timing("control_tick", self._tick_us)
        self._loop = ctx.rate_loop(
            CONTROL_LOOP, 1.0 / CONTROL_PERIOD_S, realtime=True, phase_s=params.control_phase_s
        )
        ctx.spawn("control", self._control_loop)
        ctx.spawn("state", self._state_loop)

    def _backend_counters(self) -> dict[str, int]:
        """The arm's own faults (franka: libfranka's reflexes
        and errors; its gripper's failed commands)."""
        return {
            name: getattr(self.backend, attr)
            for name, attr in (("robot_faults", "faults"), ("gripper_errors", "gripper_errors"))
            if hasattr(self.backend, attr)
        }

    # -- zenoh threads -------------------------------------------------------------------------
    def _on_command(self, msg: Command, _key: str) -> None:
        if msg.kind in (
            CommandKind.ESTOP,
            CommandKind.RESET,
            CommandKind.ENGAGE,
            CommandKind.DISENGAGE,
            CommandKind.RELEASE,
        ):
            self._commands.append(msg.kind)
            self.ctx.log.info("command %s from %s", msg.kind.value, msg.issuer)

    # -- control thread (1 kHz: no logging, no I/O) ------------------------------------------
    def _accept_targets(self) -> None:
        """Offer the targets that arrived since the last tick to the governor, in arrival order."""
        counts = self._counts
        for msg in self._targets.drain():
            dropped = self._stream.check(msg, time.time_ns())
            if dropped is not None:
                n = self._stream.counts[dropped]
                if n <= 5 or n % 1000 == 0:  # a bad stream must not flood the log
                    self.ctx.bus.warn_later(
                        "dropped target seq %d on %s: %s (#%d)",
                        msg.seq,
                        self._targets.key,
                        dropped,
                        n,
                    )
                continue
            goal = goal_from_target(msg, time.monotonic(), self.params.max_target_distance_m)
            counts["targets_used"] += 1
            if not self.core.accept(goal):
                counts["targets_rejected"] += 1
            elif goal.source_ts_ns != self._applied[0]:
                self._applied = (goal.source_ts_ns, time.time_ns())

    def _control_loop(self) -> None:
        core, counts, loop, task = self.core, self._counts, self._loop, self.task
        while self.ctx.running:
            start = time.perf_counter_ns()
            while self._commands:
                core.command(self._commands.popleft())
                counts["commands"] += 1
            self._accept_targets()
            core.tick(time.monotonic())
            counts["ticks"] += 1
            if task is not None:
                task.step(core.sim.data)
            if self._snapshot_wanted.is_set():
                self._snapshot_wanted.clear()
                self._snapshot = core.snapshot()
                self._snapshot_applied = self._applied  # read with it: the loop moves on meanwhile
                if task is not None:
                    task.judge(core.sim.data, self._snapshot.engaged)
                self._snapshot_ready.set()
            if core.ik_ns:
                self._ik_us.add(core.ik_ns / 1e3)
            self._tick_us.add((time.perf_counter_ns() - start) / 1e3)
            loop.sleep()

    # -- state thread ---------------------------------------------------------------------------
    def _state_loop(self) -> None:
        period = 1.0 / self.params.state_publish_hz
        deadline = time.monotonic()
        status: RobotStatus | None = None
        while not self.ctx.stop_event.wait(max(0.0, deadline - time.monotonic())):
            deadline = max(deadline + period, time.monotonic() - period)
            self._snapshot_ready.clear()
            self._snapshot_wanted.set()
            if not self._snapshot_ready.wait(SNAPSHOT_WAIT_S):
                continue  # the control loop is stalled or stopping
            snap = self._snapshot
            self._publish(snap, self._snapshot_applied)
            if self.task is not None:
                self.task.publish()
            if snap.status != status:
                self._counts["status_changes"] += 1
                self.ctx.log.info(
                    "status %s (engaged %s, tcp %s m)",
                    snap.status.name,
                    snap.engaged,
                    [round(float(v), 4) for v in snap.tcp_position_m],
                )
                if (
                    snap.status is RobotStatus.ROBOT_FAULT
                    and (fault := self.core.fault) is not None
                ):
                    self.ctx.log.error(
                        "the arm stopped itself: %s; `teleop reset` recovers it", fault.reason
                    )
                status = snap.status

    def _publish(self, snap: RobotSnapshot, applied: tuple[int, int]) -> None:
        source_ts, applied_ns = applied
        self._pub.put(
            snap.message(
                self.ctx.keys.session,
                self._seq,
                applied_ns if source_ts == snap.source_ts_ns else 0,
            )
        )
        self._seq += 1


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    params: Annotated[
        Path | None,
        typer.Option(
            "--params", metavar="FILE", help="JSON or YAML file overriding RobotParams fields."
        ),
    ] = None,
    scene: Annotated[
        str | None,
        typer.Option(
            help=f"Task scene ({', '.join(SCENES)}): table "
            "and objects, and TaskState on teleop/<s>/task."
        ),
    ] = None,
    scene_seed: Annotated[
        int, typer.Option(help="Trial seed of the scene's layout (object positions).")
    ] = 0,
    start_tcp: Annotated[
        str | None,
        typer.Option(
            metavar="X,Y,Z",
            help="Start with the TCP here [m, base frame] (RobotParams.start_tcp_position_m); "
            "a real arm moves there first, slowly.",
        ),
    ] = None,
    backend: Annotated[
        str,
        typer.Option(
            help=f"The arm ({', '.join(BACKENDS)}): the "
            "simulated Panda here, or a Franka over libfranka."
        ),
    ] = "mujoco",
    robot_ip: Annotated[
        str | None,
        typer.Option(
            metavar="HOST",
            help="FCI address of the Franka arm (franka backend), or of a franky-sim server.",
        ),
    ] = None,
    allow_non_realtime: Annotated[
        bool,
        typer.Option(
            help="Let libfranka run without a real-time kernel "
            "(RealtimeConfig.Ignore) on a non-loopback address: for trying a real "
            "arm from an ordinary kernel, at the risk of its communication reflexes."
        ),
    ] = False,
    limits: Annotated[
        str,
        typer.Option(
            help="Motion limits: sim (the defaults, above the datasheet: simulation "
            "only), datasheet (a real arm's ceiling) or conservative "
            "(services/robot/limit_profiles.py)."
        ),
    ] = "sim",
    ik: Annotated[
        str | None, typer.Option(help="IK step: qp or dls (RobotParams.ik_solver).")
    ] = None,
    orientation: Annotated[
        str | None,
        typer.Option(help="Orientation mapping: full, yaw or none (RobotParams.orientation_mode)."),
    ] = None,
    rotation_scale: Annotated[
        float | None,
        typer.Option(help="Scale of the mapped rotation (RobotParams.orientation_scale)."),
    ] = None,
) -> None:
    """Robot bridge: RobotTarget -> safety governor -> IK -> the arm
    (MuJoCo Panda or Franka, 1 kHz) -> RobotState."""
    try:
        start_tcp_m = None if start_tcp is None else [float(v) for v in start_tcp.split(",")]
    except ValueError as exc:
        raise typer.BadParameter(
            f"want three numbers X,Y,Z in metres: {exc}", param_hint="--start-tcp"
        ) from exc
    if limits not in PROFILES:
        raise typer.BadParameter(
            f"unknown limits profile {limits!r}; choose from {', '.join(PROFILES)}",
            param_hint="--limits",
        )
    robot_params = load_params(
        RobotParams,
        params,
        {"start_tcp_position_m": "--start-tcp"},
        base=PROFILES[limits],
        start_tcp_position_m=start_tcp_m,
        ik_solver=ik,
        orientation_mode=orientation,
        orientation_scale=rotation_scale,
    )
    if scene is not None and scene not in SCENES:
        raise typer.BadParameter(
            f"unknown scene {scene!r}; choose from {', '.join(SCENES)}", param_hint="--scene"
        )
    if scene_seed < 0:
        raise typer.BadParameter("must be >= 0", param_hint="--scene-seed")
    if backend not in BACKENDS:
        raise typer.BadParameter(
            f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}",
            param_hint="--backend",
        )
    if backend == "franka" and robot_ip is None:
        raise typer.BadParameter(
            "the franka backend needs the arm's address", param_hint="--robot-ip"
        )
    if backend == "franka" and scene is not None:
        raise typer.BadParameter(
            "task scenes exist only in the MuJoCo backend's world", param_hint="--scene"
        )
    with ServiceContext("robot", zconf, session, realtime_io=True) as ctx:
        if above := robot_params.above_datasheet:
            ctx.log.warning(
                "limits above the Panda's datasheet (for the simulated arm only; a real one takes "
                "--limits datasheet): %s",
                "; ".join(above),
            )
        try:
            node = RobotNode(
                ctx, robot_params, scene, scene_seed, backend, robot_ip, allow_non_realtime
            )
        except UnreachablePose as exc:
            raise typer.BadParameter(
                str(exc), param_hint="--start-tcp or start_tcp_position_m"
            ) from exc
        ctx.run_until_stopped()
    node.backend.close()  # after the control loop has stopped
