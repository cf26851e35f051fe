"""What every differential IK of the Panda shares: the chain, its limits, its kinematics, a solve.

A differential IK moves the joint command ``q`` [rad] one bounded step per 1 ms tick towards a TCP
target pose in the base frame Σ_MB (closed-loop IK: the target's velocity fed forward plus a
correction of the pose error). :class:`DifferentialIk` owns the numbers both steps run on (the
chain's joint placements read from the Pinocchio model, the joint limits and gains as the compiled
kernels index them) and the TCP kinematics; its subclasses (:mod:`.dls`, :mod:`.qp`) own the step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from common import panda
from schemas.messages import RobotStatus
from services.robot import dls_kernel as kernel
from services.robot.params import CONTROL_PERIOD_S, RobotParams


class UnreachablePose(ValueError):
    """:meth:`DifferentialIk.solve` found no joint positions for the pose asked."""


@dataclass(slots=True)
class IkStep:
    """Result of one IK iteration."""

    q: np.ndarray  # new joint command [rad], (7,)
    condition: float  # κ of the TCP Jacobian at the previous command
    status: RobotStatus  # OK, SINGULARITY_SLOWDOWN, JOINT_LIMIT, SINGULARITY_HALT or INVALID_TARGET
    limited: bool  # the step was cut short (joint limit, step caps, singularity)
    position_error_m: float  # |target - TCP| before the step
    orientation_error_rad: float


def status_of(flags: int) -> RobotStatus:
    """The most severe status among a kernel's result bits (``dls_kernel.JOINT_LIMIT`` ...)."""
    if flags & kernel.NOT_FINITE:
        return RobotStatus.INVALID_TARGET
    if flags & kernel.SINGULARITY_HALT:
        return RobotStatus.SINGULARITY_HALT
    if flags & kernel.JOINT_LIMIT:
        return RobotStatus.JOINT_LIMIT
    if flags & kernel.SINGULARITY_SLOWDOWN:
        return RobotStatus.SINGULARITY_SLOWDOWN
    return RobotStatus.OK


def revolute_chain(model: pin.Model, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """Joint placements of ``model`` (rotations (n+1, 3, 3), translations (n+1, 3)), each in its
    parent joint's frame, the last the placement of ``frame`` in the last joint's; ValueError unless
    the model is a serial chain of seven revolute-z joints ending in ``frame`` (as the Panda arm:
    the kernel's null-space task needs exactly one redundant joint)."""
    tip = model.frames[model.getFrameId(frame)]
    if model.njoints - 1 != 7:
        raise ValueError(
            "the IK kernel needs 7 joints (6-D task + "
            f"1 redundant); the model has {model.njoints - 1}"
        )
    for j in range(1, model.njoints):
        if model.joints[j].shortname() != "JointModelRZ" or model.parents[j] != j - 1:
            raise ValueError(
                "the IK kernel needs a serial chain of revolute-z joints; joint "
                f"{model.names[j]!r} is {model.joints[j].shortname()} on parent {model.parents[j]}"
            )
    if tip.parentJoint != model.njoints - 1:
        raise ValueError(f"frame {frame!r} is not on the last joint of the chain")
    placements = [model.jointPlacements[j] for j in range(1, model.njoints)] + [tip.placement]
    return (
        np.array([m.rotation for m in placements]),
        np.array([m.translation for m in placements]),
    )


class DifferentialIk(ABC):
    """One bounded IK step per tick on an arm-only Pinocchio model (nq = 7).

    ``J``, ``tcp_position`` and ``tcp_rotation`` hold the kinematics of the joint positions last
    given to :meth:`update_kinematics` or returned by :meth:`step` (overwritten in place).
    """

    def __init__(self, model: pin.Model, params: RobotParams):
        self.model = model
        self.data = model.createData()
        self.tcp = model.getFrameId(panda.TCP_FRAME)
        self._rotations, self._translations = revolute_chain(model, panda.TCP_FRAME)
        margin = params.joint_limit_margin_rad
        lower = model.lowerPositionLimit + margin
        upper = model.upperPositionLimit - margin
        step_caps = params.joint_step_caps_rad
        accel_steps = (
            np.array(params.joint_accel_limits_rad_s2) * CONTROL_PERIOD_S**2
        )  # per tick² [rad]
        # Beyond the distance a joint needs to stop from its step cap (n = cap / a·dt² braking
        # ticks), the caps are tighter than the joint-limit braking.
        n = step_caps / accel_steps
        braking_distance = accel_steps * n * (n + 1) / 2 + step_caps
        self._limits = np.empty((8, 7))  # rows: dls_kernel.LOWER ... HOME
        self._limits[kernel.LOWER], self._limits[kernel.UPPER] = lower, upper
        self._limits[kernel.FREE_LOWER] = lower + braking_distance
        self._limits[kernel.FREE_UPPER] = upper - braking_distance
        self._limits[kernel.ACCEL_STEP], self._limits[kernel.INV_ACCEL_STEP] = (
            accel_steps,
            1.0 / accel_steps,
        )
        self._limits[kernel.INV_STEP_CAP] = 1.0 / step_caps
        self._limits[kernel.HOME] = panda.HOME_Q
        self._gains = np.empty(8)  # dls_kernel.GAIN ... PERIOD
        self._gains[kernel.GAIN] = (
            params.ik_gain_per_s * CONTROL_PERIOD_S
        )  # share of the pose error per tick
        self._gains[kernel.POSTURE_GAIN] = params.posture_gain_per_s * CONTROL_PERIOD_S
        self._gains[kernel.DAMPING_SQ] = params.ik_damping**2
        self._gains[kernel.MAX_TCP_STEP] = params.ee_speed_limit_m_s * CONTROL_PERIOD_S
        self._gains[kernel.MAX_TCP_ROTATION] = (
            params.ee_angular_speed_limit_rad_s * CONTROL_PERIOD_S
        )
        self._gains[kernel.SLOWDOWN_COND] = params.singularity_slowdown_cond
        self._gains[kernel.HALT_COND] = params.singularity_halt_cond
        self._gains[kernel.PERIOD] = CONTROL_PERIOD_S
        self._dq = np.zeros(7)  # last step [rad]
        self._eigenvectors = np.eye(7)  # right singular vectors of the last step's J (columns)
        self._zero_twist = np.zeros(6)
        self._report = np.empty(3)  # dls_kernel.CONDITION, POSITION_ERROR, ORIENTATION_ERROR
        self.J = np.empty((6, 7))
        self.tcp_position = np.empty(3)
        self.tcp_rotation = np.empty((3, 3))
        # One step at the home posture seeds the step's warm starts (Jacobi's eigenvectors, the QP's
        # solver); the kernels themselves were compiled at import.
        home = self.tcp_pose(panda.HOME_Q)
        self.step(panda.HOME_Q, home.translation, home.rotation)
        self.stop()

    @property
    def q_home(self) -> np.ndarray:
        """Posture the null-space task pulls towards [rad] (a copy)."""
        return self._limits[kernel.HOME].copy()

    @q_home.setter
    def q_home(self, q: np.ndarray) -> None:
        self._limits[kernel.HOME] = q

    # -- kinematics ----------------------------------------------------------------------------
    def tcp_pose(self, q: np.ndarray) -> pin.SE3:
        """TCP pose in Σ_MB for joint positions ``q``, by Pinocchio (a copy)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, self.tcp))

    def update_kinematics(self, q: np.ndarray) -> None:
        """TCP pose and 6×7 TCP Jacobian (linear; angular, base-aligned) of ``q`` into
        ``tcp_position``, ``tcp_rotation`` and ``J``."""
        kernel.chain_kinematics(
            q, self._rotations, self._translations, self.J, self.tcp_position, self.tcp_rotation
        )

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6×7 TCP Jacobian of ``q`` (a copy; updates the kinematics)."""
        self.update_kinematics(q)
        return self.J.copy()

    # -- one iteration ------------------------------------------------------------------------
    @abstractmethod
    def step(
        self,
        q: np.ndarray,
        target_position: np.ndarray,
        target_rotation: np.ndarray,
        target_twist: np.ndarray | None = None,
        kinematics_of_q: bool = False,
    ) -> IkStep:
        """One iteration from joint command ``q`` towards the target TCP pose (Σ_MB, m / 3×3).

        ``target_twist`` (linear [m/s], angular [rad/s], base frame) is the target's own motion,
        fed forward so that a moving target is tracked without lag; the pose error is corrected
        at ``ik_gain_per_s``. ``q`` is the command of the previous step (the IK remembers that
        step to limit joint accelerations). ``kinematics_of_q``: ``J`` and ``tcp_*`` already hold
        the kinematics of ``q`` (they are then not computed again). Afterwards they hold those of
        the step's result.
        """

    def solve(
        self,
        q: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        tolerance_m: float = 1e-5,
        max_steps: int = 5000,
    ) -> np.ndarray:
        """Joint positions [rad] with the TCP at ``position`` / ``rotation`` (Σ_MB), by steps from
        ``q`` (bounded like any other, so the path there respects every limit);
        UnreachablePose if out of reach."""
        self.stop()
        for _ in range(max_steps):
            result = self.step(q, position, rotation)
            q = result.q
            if result.position_error_m < tolerance_m and result.orientation_error_rad < 1e-4:
                self.stop()
                return q
        raise UnreachablePose(
            f"TCP pose at {np.round(position, 3).tolist()} m not reached from "
            f"the start configuration ({result.position_error_m * 1e3:.1f} mm "
            f"off, status {result.status.name})"
        )

    def stop(self) -> None:
        """The joints were stopped (e-stop): the next step starts from rest."""
        self._dq[:] = 0.0
