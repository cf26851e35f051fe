"""Differential inverse kinematics of the Panda: one damped-least-squares iteration per tick.

Each 1 ms tick moves the joint command ``q`` [rad] one step towards a TCP target pose in the base
frame Σ_MB (closed-loop IK: the target's velocity fed forward plus a correction of the pose
error). The step is bounded, in this order, by

1. per-joint step caps (velocity limits × dt) and the TCP step (EE speed limits × dt), scaling
   the whole step so its direction is kept,
2. the joint position limits shrunk by a margin: a joint may approach its bound only as fast
   as it can still stop there (at its acceleration limit); a joint that would go faster is held
   to that and the other joints re-solve for the rest of the step,
3. the distance to a singularity, measured by the condition number κ of the 6×7 TCP Jacobian
   (MoveIt Servo's measure): above ``singularity_slowdown_cond`` a step that increases κ is
   scaled down linearly towards zero at ``singularity_halt_cond``, and a step that would reach
   ``singularity_halt_cond`` is not taken (halt); steps that decrease κ are never slowed, so the
   arm can always back out,
4. joint acceleration limits: the step differs from the previous one by at most a·dt² per joint
   (the direction of that change is kept), so the torque controller can follow the command;
   the joint position bounds of 2. still win.

A posture task pulls towards the home configuration in the exact null space of the Jacobian
(the 7th right singular vector), which keeps the redundant elbow away from joint limits without
moving the TCP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesdd

from common import panda
from schemas.messages import RobotStatus
from services.robot.params import CONTROL_PERIOD_S, RobotParams

_WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class UnreachablePose(ValueError):
    """:meth:`DlsIk.solve` found no joint positions for the pose asked."""


@dataclass(slots=True)
class IkStep:
    """Result of one IK iteration."""

    q: np.ndarray  # new joint command [rad], (7,)
    condition: float  # κ of the TCP Jacobian at the previous command
    status: RobotStatus  # OK, SINGULARITY_SLOWDOWN, JOINT_LIMIT or SINGULARITY_HALT
    limited: bool  # the step was cut short (joint limit, step caps, singularity, acceleration)
    position_error_m: float  # |target - TCP| before the step
    orientation_error_rad: float


class DlsIk:
    """Damped-least-squares IK iteration on an arm-only Pinocchio model (nq = 7)."""

    def __init__(self, model: pin.Model, params: RobotParams):
        self.model = model
        self.data = model.createData()
        self.tcp = model.getFrameId(panda.TCP_FRAME)
        margin = params.joint_limit_margin_rad
        self.lower = model.lowerPositionLimit + margin
        self.upper = model.upperPositionLimit - margin
        self.step_caps = params.joint_step_caps_rad
        self.accel_steps = np.array(params.joint_accel_limits_rad_s2) * CONTROL_PERIOD_S**2  # per tick² [rad]
        self._dq = np.zeros(7)  # last step [rad]
        self._inv_step_caps = 1.0 / self.step_caps
        self._inv_accel_steps = 1.0 / self.accel_steps
        # Beyond the distance a joint needs to stop from its step cap (n = cap / a·dt² braking
        # ticks), the caps are tighter than the joint-limit braking.
        n = self.step_caps / self.accel_steps
        braking_distance = self.accel_steps * n * (n + 1) / 2 + self.step_caps
        self._free_lower = (self.lower + braking_distance).tolist()
        self._free_upper = (self.upper - braking_distance).tolist()
        self.max_tcp_step_m = params.ee_speed_limit_m_s * CONTROL_PERIOD_S
        self.max_tcp_rotation_rad = params.ee_angular_speed_limit_rad_s * CONTROL_PERIOD_S
        self.damping_sq = params.ik_damping**2
        self.gain = params.ik_gain_per_s * CONTROL_PERIOD_S  # fraction of the pose error corrected per tick
        self.posture_gain = params.posture_gain_per_s * CONTROL_PERIOD_S
        self.slowdown_cond = params.singularity_slowdown_cond
        self.halt_cond = params.singularity_halt_cond
        self.q_home = panda.HOME_Q.copy()
        self._eye6 = np.eye(6)
        self._error = np.empty(6)

    # -- kinematics ----------------------------------------------------------------------------
    def tcp_pose(self, q: np.ndarray) -> pin.SE3:
        """TCP pose in Σ_MB for joint positions ``q`` (a copy)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, self.tcp))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6×7 TCP Jacobian (linear; angular) in the base-aligned frame; also updates the TCP pose."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.tcp)
        return pin.getFrameJacobian(self.model, self.data, self.tcp, _WORLD)

    @staticmethod
    def condition_number(singular_values: np.ndarray) -> float:
        """κ(J) = σ_max / σ_min (inf at a singularity)."""
        return float(singular_values[0] / singular_values[-1]) if singular_values[-1] > 1e-12 else math.inf

    # -- one iteration ------------------------------------------------------------------------
    def step(self, q: np.ndarray, target_position: np.ndarray, target_rotation: np.ndarray,
             target_twist: np.ndarray | None = None, jacobian: np.ndarray | None = None) -> IkStep:
        """One iteration from joint command ``q`` towards the target TCP pose (Σ_MB, m / 3×3).

        ``target_twist`` (linear [m/s], angular [rad/s], base frame) is the target's own motion,
        fed forward so that a moving target is tracked without lag; the pose error is corrected
        at ``ik_gain_per_s``. ``q`` is the command of the previous step (the IK remembers that
        step to limit joint accelerations). ``jacobian``: ``self.jacobian(q)``, if the caller has
        just computed it (the kinematics of ``q`` are then not computed again).
        """
        J = self.jacobian(q) if jacobian is None else jacobian
        tcp = self.data.oMf[self.tcp]
        e = self._error
        e[:3] = target_position - tcp.translation
        e[3:] = pin.log3(target_rotation @ tcp.rotation.T)  # world-frame rotation error [rad]
        U, s, Vt = self._svd(J)  # Vt is 7×7: its last row spans the null space of J
        cond = self.condition_number(s)
        # damped pseudo-inverse V diag(σ / (σ² + λ²)) Uᵀ
        J_pinv = (Vt[:6].T * (s / (s * s + self.damping_sq))) @ U.T
        null = Vt[6]
        task = self.gain * e if target_twist is None else self.gain * e + CONTROL_PERIOD_S * target_twist
        dq = J_pinv @ task + null * (self.posture_gain * float(null @ (self.q_home - q)))

        status = RobotStatus.OK
        scale = self._step_scale(J, dq)
        limited = scale < 1.0
        dq *= scale
        # Joint limits: near a limit a joint may only move as fast as it can still stop before it.
        # (Far from every limit the step caps are the tighter bound: nothing to check.)
        near_limit = not all(lo < x < hi for lo, x, hi in zip(self._free_lower, q.tolist(), self._free_upper))
        if near_limit:
            up, down = self._braking_steps(self.upper - q), -self._braking_steps(q - self.lower)
            blocked = (dq > up) | (dq < down)
            if blocked.any():
                status = RobotStatus.JOINT_LIMIT
                limited = True
                dq = self._resolve_blocked(J, scale * task, np.minimum(np.maximum(dq, down), up), blocked)
                dq *= self._step_scale(J, dq)

        if cond > self.slowdown_cond:
            scale = 1.0
            cond_after = self._condition_after(q + dq)
            if cond_after >= self.halt_cond and cond_after > cond:
                scale = 0.0
            elif cond_after > cond:  # moving towards the singularity: slow down
                scale = (self.halt_cond - cond) / (self.halt_cond - self.slowdown_cond)
            if scale == 0.0:
                status = RobotStatus.SINGULARITY_HALT
            else:
                status = max(status, RobotStatus.SINGULARITY_SLOWDOWN)
            if scale < 1.0:
                limited = True
                dq *= scale
        change = dq - self._dq
        ratio = max(map(abs, (change * self._inv_accel_steps).tolist()))
        if ratio > 1.0:  # joint accelerations beyond what the drives can follow
            dq = self._dq + change / ratio
        if near_limit:
            dq = np.minimum(np.maximum(dq, down), up)  # the joint limits win over smoothness
        self._dq = dq
        ex, ey, ez, rx, ry, rz = e.tolist()
        return IkStep(q + dq, cond, status, limited, math.hypot(ex, ey, ez), math.hypot(rx, ry, rz))

    def solve(self, q: np.ndarray, position: np.ndarray, rotation: np.ndarray,
              tolerance_m: float = 1e-5, max_steps: int = 5000) -> np.ndarray:
        """Joint positions [rad] with the TCP at ``position`` / ``rotation`` (Σ_MB), by steps from ``q``
        (bounded like any other, so the path there respects every limit); UnreachablePose if out of reach."""
        self.stop()
        for _ in range(max_steps):
            result = self.step(q, position, rotation)
            q = result.q
            if result.position_error_m < tolerance_m and result.orientation_error_rad < 1e-4:
                self.stop()
                return q
        raise UnreachablePose(f"TCP pose at {np.round(position, 3).tolist()} m not reached from the start "
                              f"configuration ({result.position_error_m * 1e3:.1f} mm off, status {result.status.name})")

    def stop(self) -> None:
        """The joints were stopped (e-stop): the next step starts from rest."""
        self._dq = np.zeros(7)

    def _braking_steps(self, distance: np.ndarray) -> np.ndarray:
        """Largest step per tick [rad] from which each joint can still stop within ``distance``.

        Braking from n steps of a·dt² covers a·dt²·n(n+1)/2 (as services.robot.motion); never
        more than the distance itself.
        """
        distance = np.maximum(distance, 0.0)
        n = (np.sqrt(1.0 + 8.0 * distance / self.accel_steps) - 1.0) / 2.0
        return np.minimum(n * self.accel_steps, distance)

    def _resolve_blocked(self, J, task, dq_clipped, blocked) -> np.ndarray:
        """Freeze blocked joints at their bound; the free joints take the rest of the task step."""
        J_free = J.copy()
        J_free[:, blocked] = 0.0
        residual = task - J[:, blocked] @ dq_clipped[blocked]
        dq_free = J_free.T @ np.linalg.solve(J_free @ J_free.T + self.damping_sq * self._eye6, residual)
        return np.where(blocked, dq_clipped, dq_free)

    def _step_scale(self, J: np.ndarray, dq: np.ndarray) -> float:
        """Largest factor <= 1 keeping every joint step and the TCP step within their caps."""
        scale = 1.0
        joint_ratio = max(map(abs, (dq * self._inv_step_caps).tolist()))
        if joint_ratio > 1.0:
            scale = 1.0 / joint_ratio
        vx, vy, vz, wx, wy, wz = (J @ dq).tolist()  # plain floats: cheaper than numpy for 6 values
        linear, angular = math.hypot(vx, vy, vz), math.hypot(wx, wy, wz)
        if linear > self.max_tcp_step_m:
            scale = min(scale, self.max_tcp_step_m / linear)
        if angular > self.max_tcp_rotation_rad:
            scale = min(scale, self.max_tcp_rotation_rad / angular)
        return scale

    def _condition_after(self, q: np.ndarray) -> float:
        """κ at a candidate command (overwrites the Jacobian data of the current one)."""
        J = self.jacobian(q)
        s, info = dgesdd(J, compute_uv=0)[1::2]
        return self.condition_number(s if info == 0 else np.linalg.svd(J, compute_uv=False))

    @staticmethod
    def _svd(J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full SVD; LAPACK's dgesdd directly costs 9 µs where numpy's wrapper costs 15."""
        U, s, Vt, info = dgesdd(J)
        return (U, s, Vt) if info == 0 else np.linalg.svd(J)
