"""One 1 kHz control tick of the robot bridge: governor -> IK -> the arm's backend.

The backend (services/robot/backends/) is the arm: by default the MuJoCo Panda in this process
(joint PD + feedforward -> physics), or a real Franka over libfranka. No I/O here beyond the
backend's: the node feeds targets and commands in and reads snapshots out; tests drive the same
object with real MuJoCo and Pinocchio, without a bus.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from common import panda
from schemas.messages import CommandKind, RobotState, RobotStatus, RobotTarget
from services.robot.backends.base import BackendFault, RobotBackend
from services.robot.backends.mujoco import MujocoBackend
from services.robot.ik import IkStep, make_ik
from services.robot.motion import AchievedPose
from services.robot.params import CONTROL_PERIOD_S, RobotParams
from services.robot.safety import Goal, GovernorOutput, TargetGovernor


@dataclass(slots=True)
class RobotSnapshot:
    """The measured robot state at one tick, copied out of the loop."""

    measured_ts_ns: int
    joint_positions_rad: np.ndarray  # 7 arm joints
    tcp_position_m: np.ndarray  # Σ_MB
    tcp_quaternion: np.ndarray  # (w, x, y, z)
    gripper_width_m: float
    status: RobotStatus  # most severe status since the previous snapshot
    engaged: bool
    source_ts_ns: int | None

    def message(self, session: str, seq: int, applied_ns: int = 0) -> RobotState:
        """This state as the bus carries it; ``applied_ns``: when the target it follows was first
        commanded (0: not known)."""
        return RobotState(
            session=session,
            seq=seq,
            # without a target in use the state derives from nothing but its own sample
            source_ts_ns=self.source_ts_ns
            if self.source_ts_ns is not None
            else self.measured_ts_ns,
            measured_ts_ns=self.measured_ts_ns,
            source_applied_ts_ns=applied_ns,
            joint_positions_rad=[float(v) for v in self.joint_positions_rad],
            ee_position_m=tuple(float(v) for v in self.tcp_position_m),
            ee_quaternion=tuple(float(v) for v in self.tcp_quaternion),
            gripper_width_m=self.gripper_width_m,
            status=self.status,
            engaged=self.engaged,
        )


class RobotCore:
    """Governor, IK and the arm's backend (default: the simulated Panda),
    advanced one control period per tick.

    A fault of the arm itself (a reflex) latches the governor's hold as an e-stop does, with status
    ROBOT_FAULT; only RESET recovers the arm, and it then holds disengaged where it stopped.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        scene: panda.SceneFn | None = None,
        q_arm: np.ndarray | None = None,
        backend: RobotBackend | None = None,
    ):
        self.params = params or RobotParams()
        self.backend = backend or MujocoBackend(self.params, scene)
        self.ik = make_ik(self.backend.arm_model, self.params)
        if q_arm is None and self.params.start_tcp_position_m is not None:
            ready = self.ik.tcp_pose(panda.HOME_Q)
            q_arm = self.ik.solve(
                panda.HOME_Q, np.array(self.params.start_tcp_position_m), ready.rotation
            )
        self.backend.start(q_arm)
        self.q_cmd = self.backend.q_arm if q_arm is None else np.array(q_arm, dtype=float)
        self.ik.q_home = self.q_cmd.copy()  # the posture task keeps the start's elbow
        self.ik.update_kinematics(self.q_cmd)
        self._dq_cmd = np.zeros(7)  # commanded joint velocity of the last tick [rad/s]
        self.governor = TargetGovernor(
            self.params, self.ik.tcp_position, self.ik.tcp_rotation
        )  # it copies them
        self._limited = False  # the last IK step was cut short
        self.last_output: GovernorOutput | None = None
        self.last_ik: IkStep | None = None
        self.status = RobotStatus.NOT_ENGAGED
        self.ik_ns = 0  # duration of this tick's IK iteration [ns]; 0 if none ran
        self._worst = RobotStatus.OK
        self.fault: BackendFault | None = (
            None  # the arm's own stop, latched until a RESET recovers it
        )

    @property
    def sim(self):
        """The MuJoCo backend's PandaSim (task scenes, tests and benches of the simulated arm)."""
        return self.backend.sim

    @property
    def controller(self):
        """The MuJoCo backend's joint PD."""
        return self.backend.controller

    def receive(self, target: RobotTarget, now_s: float) -> bool:
        """A new target arrived at ``now_s``; False if it was rejected."""
        return self.governor.receive(target, now_s)

    def accept(self, goal: Goal | None) -> bool:
        """A target converted off the control thread by :func:`goal_from_target`."""
        return self.governor.accept(goal)

    def command(self, kind: CommandKind) -> None:
        if kind is CommandKind.RESET and self.fault is not None:
            if not self.backend.recover():
                return  # still faulted: the hold stays latched
            self.fault = None
            # the arm stopped where its reflex left it: command from there, at rest
            self.q_cmd = self.backend.q_arm
            self._dq_cmd = np.zeros(7)
            self.ik.stop()
            self.ik.update_kinematics(self.q_cmd)
            self.governor.pose.hold_at(self.ik.tcp_position, self.ik.tcp_rotation)
        self.governor.command(kind)

    def tick(self, now_s: float) -> RobotStatus:
        """One control period; ``now_s`` is the caller's monotonic time [s]."""
        # The IK holds the kinematics of the joint command (its last step computed them): the TCP
        # pose that step reached (for the governor) and the Jacobian this tick's step starts from.
        achieved = AchievedPose(
            self.ik.tcp_position.copy(), self.ik.tcp_rotation.copy(), self._limited
        )
        if self.fault is None and (fault := self.backend.fault) is not None:
            self.fault = fault
            self.governor.command(
                CommandKind.ESTOP
            )  # hold and refuse to engage until RESET recovers it
        out = self.governor.update(now_s, achieved)
        if out.status is RobotStatus.ESTOP:  # every joint holds its command, not only the TCP
            dq_cmd = np.zeros(7)
            self.ik.stop()
            self.ik_ns = 0
            self._limited = False
        else:
            start = time.perf_counter_ns()
            ik = self.ik.step(
                self.q_cmd, out.position, out.rotation, out.twist, kinematics_of_q=True
            )
            self.ik_ns = time.perf_counter_ns() - start
            self.last_ik = ik
            dq_cmd = (ik.q - self.q_cmd) / CONTROL_PERIOD_S
            self.q_cmd = ik.q
            self._limited = ik.limited
        # an e-stop stops the command at once: the PD brakes, no feedforward of that step
        ddq_cmd = (
            np.zeros(7)
            if out.status is RobotStatus.ESTOP
            else (dq_cmd - self._dq_cmd) / CONTROL_PERIOD_S
        )
        self._dq_cmd = dq_cmd
        self.backend.command(self.q_cmd, dq_cmd, ddq_cmd, out.gripper_closed)
        self.last_output = out
        self.status = max(out.status, self.last_ik.status) if self.last_ik else out.status
        if self.fault is not None:
            self.status = RobotStatus.ROBOT_FAULT
        self._worst = max(self._worst, self.status)
        return self.status

    def snapshot(self, measured_ts_ns: int | None = None) -> RobotSnapshot:
        """Measured state now (``measured_ts_ns``: epoch ns, default the clock's; an offline run
        passes its own); its status is the worst since the previous snapshot."""
        out = self.last_output
        worst, self._worst = self._worst, RobotStatus.OK
        arm = self.backend.read()
        return RobotSnapshot(
            time.time_ns() if measured_ts_ns is None else measured_ts_ns,
            arm.joint_positions_rad,
            arm.tcp_position_m,
            arm.tcp_quaternion,
            arm.gripper_width_m,
            max(worst, self.status),
            bool(out and out.engaged),
            out.source_ts_ns if out else None,
        )
