"""A Franka FR3 / Panda over libfranka (franky): the robot bridge's second backend.

How the stream of teleop targets becomes motions libfranka accepts at 1 kHz: the governor and the
IK above this backend already turn the targets into a joint command every 1 ms that is bounded in
velocity and acceleration (services/robot/safety.py, ik.py). That command is the reference of one
long-lived ``franky.JointImpedanceTrackingMotion``: each tick sets its joint positions and
velocities (and, with ``franka_acceleration_feedforward``, the torque M(q)·q̈ by Pinocchio on the
robot's own model: franka_model.py); franky's controller, inside libfranka's 1 kHz loop, sends the
torques K·(q_ref − q) + D·(q̇_ref − q̇) + τ_ff + Coriolis (the robot adds gravity), each change at
most ``franka_max_torque_step_nm`` per cycle (the FR3's own torque-rate limit is 1000 Nm/s). Why
this motion type:

- torques are the one libfranka interface without motion-generator continuity checks (the
  joint/Cartesian velocity, acceleration and jerk discontinuity reflexes), and their rate is
  limited: nothing the stream does can trip those reflexes;
- the reference is read by libfranka's loop each cycle whatever our Python loop does: a tick that
  comes late (GIL, scheduling) leaves the spring on the last reference, where a motion generator
  fed from Python would have to produce a new setpoint every millisecond or be aborted;
- replacing an asynchronous ``JointMotion`` / ``CartesianMotion`` at each target re-plans a
  time-optimal (Ruckig) motion to a target that is only 1 ms ahead: measured against franky-sim
  (2026-12-18) at 1 kHz and 50 Hz replacements of a 0.3 rad, 0.5 Hz joint sine it diverged
  (0.98-2.7 rad off), where the impedance tracked it within 2.9 mrad mean (7.8 max) with the
  feedforward, 6.3 without;
- it is compliant: a collision meets a spring, not a position servo.

Gains: the MuJoCo backend's PD gains (600 Nm/rad on the big joints) drove franky-sim's FR3 into a
growing 1-2 Hz oscillation of the shoulder within 5 s of a circle drawn through the stack, where
the arm reaches up near the base; half the stiffness and 0.7 of the damping held it (replayed
target stream, 2026-12-18). The acceleration feedforward, which halves the error on a smooth joint
sine, made the stack's circle worse (RMS 3.1-6.3 mm per axis against 2.9-3.5 without): the IK's
acceleration changes sign from tick to tick and the torque-rate limit delivers it distorted.

Faults: when libfranka ends the motion (a reflex, a limit violation, the connection), the backend
reports a :class:`BackendFault` with libfranka's message and error flags and ignores commands;
the arm is held by its own controller. :meth:`FrankaBackend.recover` (the operator's RESET, never
on its own) runs libfranka's automatic error recovery and starts a new tracking motion where the
arm stopped.

Real-time: libfranka refuses to run without a real-time kernel unless told to ignore it
(``RealtimeConfig.Ignore``). That is allowed only with ``allow_non_realtime`` or for a loopback
address (a simulator such as franky-sim), and logged as a warning each time: on a real arm,
missed cycles end in ``communication_constraints_violation`` reflexes. See docs/robots.md.

The gripper (Franka Hand, ``franky.Gripper``) runs on a thread of its own: its commands block for
the whole finger motion (about a second). A grasp decision closes it with ``grasp`` (at
``gripper_force_limit_n``, any object width accepted), a release opens it with ``move``.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import socket
import threading
import time

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from common.quaternion import from_rotation
from common.rate import REALTIME_PRIORITY, request_realtime
from services.robot.backends.base import ArmReading, BackendFault, RobotBackend
from services.robot.backends.franka_model import arm_model
from services.robot.params import RobotParams

log = logging.getLogger(__name__)

#: How long the arm settles on the start pose's reference before the control loop takes over [s].
START_SETTLE_S = 0.5
#: How often the gripper thread reads the finger width while no command runs [s].
GRIPPER_POLL_S = 0.1


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is this machine's loopback: a simulator,
    not an arm."""
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def realtime_config(host: str, allow_non_realtime: bool):
    """libfranka's real-time setting for ``host``: Enforce, unless allowed otherwise
    (then loudly)."""
    import franky

    if allow_non_realtime or is_loopback(host):
        log.warning(
            "libfranka real-time checks are OFF (RealtimeConfig.Ignore) for %s (%s): fine for a "
            "simulator; on a real arm run a PREEMPT_RT kernel instead, or expect "
            "communication_constraints_violation reflexes",
            host,
            "--allow-non-realtime" if allow_non_realtime else "a loopback address",
        )
        return franky.RealtimeConfig.Ignore
    return franky.RealtimeConfig.Enforce


@contextlib.contextmanager
def libfranka_thread_priority():
    """Start libfranka's control thread (it inherits its creator's scheduling) under SCHED_FIFO, one
    step above the robot's own loop: it must answer every 1 ms state within the cycle (a real arm
    stops on missed cycles). With ``RealtimeConfig.Enforce`` libfranka raises it itself; with Ignore
    it would stay at the creator's priority. So raised, franky-sim saw 0.1-0.6 % of its states
    answered later than 1 ms on this host at load average 10-30 (2 cores, other stacks running)."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except (AttributeError, OSError):
        yield
        return
    raised = request_realtime(REALTIME_PRIORITY + 1)
    try:
        yield
    finally:
        if raised:
            os.sched_setscheduler(0, policy, param)


class _GripperThread:
    """Follows the latest grasp decision with blocking franky.Gripper commands; reads the width."""

    def __init__(self, gripper, params: RobotParams):
        self._gripper = gripper
        self._params = params
        self._wanted: bool | None = None  # closed?
        self._done: bool | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.width_m = self._width()
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name="franka-gripper", daemon=True)
        self._thread.start()

    def _width(self) -> float:
        return max(
            0.0, float(self._gripper.width)
        )  # franky-sim's closed fingers read a fraction of a mm below 0

    def want(self, closed: bool) -> None:
        if closed != self._wanted:
            self._wanted = closed
            self._wake.set()

    def _run(self) -> None:
        import franky

        p = self._params
        while not self._stop.is_set():
            self._wake.wait(GRIPPER_POLL_S)
            self._wake.clear()
            wanted = self._wanted
            try:
                if wanted is not None and wanted != self._done:
                    if wanted:
                        self._gripper.grasp(
                            p.gripper_closed_width_m,
                            p.gripper_speed_m_s,
                            p.gripper_force_limit_n,
                            epsilon_inner=0.005,
                            epsilon_outer=p.gripper_open_width_m,
                        )
                    else:
                        self._gripper.move(p.gripper_open_width_m, p.gripper_speed_m_s)
                    self._done = wanted
                self.width_m = self._width()
            except (
                franky.Exception
            ) as exc:  # e.g. a move blocked by an object: the next decision retries
                self.errors += 1
                self._done = wanted
                log.warning("gripper command failed (%s): %s", "grasp" if wanted else "open", exc)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5.0)


class FrankaBackend(RobotBackend):
    """One Franka arm (and its hand, if it has one) at ``host``: FCI over libfranka, via franky."""

    name = "franka"

    def __init__(self, params: RobotParams, host: str, allow_non_realtime: bool = False):
        import franky

        self._franky = franky
        self._params = params
        self.host = host
        self.robot = franky.Robot(host, realtime_config=realtime_config(host, allow_non_realtime))
        state = self.robot.state
        self._arm_model = arm_model(
            self.robot.model_urdf, state.F_T_EE.matrix, state.m_ee, state.F_x_Cee, state.I_ee
        )
        # the feedforward M(q)·q̈ is RNEA at rest without gravity
        # (the robot compensates gravity itself)
        self._dynamics = pin.Model(self._arm_model)
        self._dynamics.gravity = pin.Motion.Zero()
        self._dynamics_data = self._dynamics.createData()
        self._kinematics = self._arm_model.createData()
        self._tcp = self._arm_model.getFrameId("tcp")
        self._zero = np.zeros(7)
        self._motion = None
        self._fault: BackendFault | None = None
        self._fault_reading: ArmReading | None = None
        self.faults = 0
        try:
            self._gripper = _GripperThread(franky.Gripper(host), params)
        except franky.Exception as exc:
            log.warning(
                "no gripper at %s (%s): the grasp decisions are ignored, width reported 0",
                host,
                exc,
            )
            self._gripper = None

    # -- RobotBackend ---------------------------------------------------------------------------
    @property
    def arm_model(self) -> pin.Model:
        return self._arm_model

    @property
    def q_arm(self) -> np.ndarray:
        return np.array(self.robot.current_joint_positions, dtype=float)

    def start(self, q_arm: np.ndarray | None) -> None:
        if q_arm is not None:
            log.warning(
                "moving the arm to the start pose q = %s rad at %.0f %% of its dynamics limits",
                np.round(q_arm, 3).tolist(),
                100 * self._params.franka_start_dynamics_factor,
            )
            self.robot.relative_dynamics_factor = self._params.franka_start_dynamics_factor
            self.robot.move(self._franky.JointMotion(np.asarray(q_arm, dtype=float)))
        # the reference starts at the start pose itself, not at where the position motion left the
        # arm (up to 0.05 rad off in franky-sim): the spring takes up the rest,
        # its torque rate-limited
        self._start_tracking(None if q_arm is None else np.asarray(q_arm, dtype=float))
        if q_arm is not None:
            time.sleep(START_SETTLE_S)

    def command(
        self, q_cmd: np.ndarray, dq_cmd: np.ndarray, ddq_cmd: np.ndarray, gripper_closed: bool
    ) -> None:
        if self._fault is not None:
            return
        if not self.robot.is_in_control:
            self._on_fault()
            return
        tau_ff = (
            pin.rnea(self._dynamics, self._dynamics_data, q_cmd, self._zero, ddq_cmd)
            if self._params.franka_acceleration_feedforward
            else self._zero
        )
        self._motion.set_reference(self._franky.JointReference(q=q_cmd, dq=dq_cmd, tau_ff=tau_ff))
        if self._gripper is not None:
            self._gripper.want(gripper_closed)

    def read(self) -> ArmReading:
        if self._fault is not None:
            return self._fault_reading  # outside a motion a state read waits a whole cycle
        return self._reading(self.robot.state)

    @property
    def fault(self) -> BackendFault | None:
        return self._fault

    def recover(self) -> bool:
        franky = self._franky
        try:
            if not self.robot.recover_from_errors():
                log.warning("libfranka's error recovery failed: the arm stays stopped")
                return False
            self._start_tracking()
        except franky.Exception as exc:
            log.warning("recovery failed: %s", exc)
            return False
        log.warning(
            "recovered from %s; holding at q = %s rad",
            self._fault.reason if self._fault else "no fault",
            np.round(self.q_arm, 3).tolist(),
        )
        self._fault = None
        return True

    def close(self) -> None:
        if self._gripper is not None:
            self._gripper.close()
        if self.robot.is_in_control:
            try:  # a graceful torque stop: ramps to damping only, the arm comes to rest
                self.robot.move(self._franky.TorqueStopMotion(), asynchronous=True)
                self.robot.join_motion(timeout=2.0)
            except self._franky.Exception as exc:
                log.warning("stopping the tracking motion: %s", exc)

    # -- internals --------------------------------------------------------------------------------
    @property
    def gripper_errors(self) -> int:
        return self._gripper.errors if self._gripper is not None else 0

    def _start_tracking(self, q_ref: np.ndarray | None = None) -> None:
        """A new joint impedance tracking motion, its reference ``q_ref`` or where the arm is
        (no jump)."""
        franky, p = self._franky, self._params
        self._motion = franky.JointImpedanceTrackingMotion(
            stiffness=np.array(p.franka_stiffness_nm_per_rad, dtype=float),
            damping=np.array(p.franka_damping_nms_per_rad, dtype=float),
            max_delta_tau=p.franka_max_torque_step_nm,
        )
        self._motion.set_reference(franky.JointReference(q=self.q_arm if q_ref is None else q_ref))
        with libfranka_thread_priority():
            self.robot.move(self._motion, asynchronous=True)

    def _on_fault(self) -> None:
        """libfranka ended the motion: keep why, and the state the arm stopped in."""
        franky = self._franky
        reason = "the motion ended"
        try:
            self.robot.poll_motion()  # raises what ended it
        except franky.Exception as exc:
            reason = str(exc)
        try:
            state = self.robot.state
            errors = str(state.last_motion_errors)
            self._fault_reading = self._reading(state)
        except franky.Exception as exc:  # the connection itself is gone
            errors = f"state unavailable: {exc}"
            self._fault_reading = self._fault_reading or ArmReading(
                np.zeros(7), np.zeros(3), np.array([1.0, 0, 0, 0]), 0.0
            )
        self.faults += 1
        self._fault = BackendFault(f"{reason} (errors: {errors})")

    def _reading(self, state) -> ArmReading:
        """The state's joints, and the TCP by the robot's own kinematics of them (franky-sim's
        O_T_EE is not always that of the joints it reports)."""
        q = np.array(state.q, dtype=float)
        pin.framesForwardKinematics(self._arm_model, self._kinematics, q)
        pose = self._kinematics.oMf[self._tcp]
        return ArmReading(
            q,
            pose.translation.copy(),
            from_rotation(Rotation.from_matrix(pose.rotation)),
            self._gripper.width_m if self._gripper is not None else 0.0,
        )
