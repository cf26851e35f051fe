"""The simulated Panda: MuJoCo physics stepped at 1 kHz, driven only through its actuators.

The arm moves only by the joint torques it is given (the joint state is written once, to start
at a configuration). The gripper's commanded width moves at a bounded speed and its servo
pushes with a bounded force, so it closes like the Franka Hand and squeezes an object with at
most ``gripper_force_limit_n``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from common import panda
from services.robot.params import RobotParams


class PandaSim:
    """MuJoCo model and state of one Panda (plus whatever the scene adds)."""

    def __init__(
        self,
        params: RobotParams,
        scene: panda.SceneFn | None = None,
        q_arm: np.ndarray | None = None,
    ):
        self.model = panda.load_mujoco(scene)
        self.data = mujoco.MjData(self.model)
        m = self.model
        joints = [m.joint(n) for n in (*panda.ARM_JOINTS, *panda.FINGER_JOINTS)]
        self._qpos_idx = np.array([j.qposadr[0] for j in joints])
        self._dof_idx = np.array([j.dofadr[0] for j in joints[:7]])
        self._arm_act = np.array([m.actuator(f"{n}_torque").id for n in panda.ARM_JOINTS])
        self._gripper_act = m.actuator(panda.GRIPPER_ACTUATOR).id
        self._tcp = m.site(panda.TCP_FRAME).id
        self._tendon = m.tendon(panda.GRIPPER_TENDON).id
        m.actuator_forcerange[self._gripper_act] = [
            -params.gripper_force_limit_n,
            params.gripper_force_limit_n,
        ]
        self._open_width = params.gripper_open_width_m
        self._closed_width = params.gripper_closed_width_m
        self._width_step = params.gripper_speed_m_s * m.opt.timestep
        mujoco.mj_resetDataKeyframe(m, self.data, m.key(panda.HOME_KEY).id)
        if q_arm is not None:
            self.data.qpos[self._qpos_idx[:7]] = q_arm
        mujoco.mj_forward(m, self.data)
        self.gripper_width_cmd_m = self.gripper_width_m
        self._quat = np.empty(4)

    @property
    def q_full(self) -> np.ndarray:
        """Arm and finger joint positions [rad, m], (9,), in Pinocchio's order."""
        return self.data.qpos[self._qpos_idx]

    @property
    def q_arm(self) -> np.ndarray:
        return self.data.qpos[self._qpos_idx[:7]]

    @property
    def dq_arm(self) -> np.ndarray:
        return self.data.qvel[self._dof_idx]

    @property
    def tcp_position(self) -> np.ndarray:
        """Measured TCP position [m, Σ_MB] (a copy)."""
        return self.data.site_xpos[self._tcp].copy()

    @property
    def tcp_rotation(self) -> np.ndarray:
        return self.data.site_xmat[self._tcp].reshape(3, 3).copy()

    @property
    def tcp_quaternion(self) -> np.ndarray:
        """Measured TCP orientation (w, x, y, z)."""
        mujoco.mju_mat2Quat(self._quat, self.data.site_xmat[self._tcp])
        return self._quat.copy()

    @property
    def gripper_width_m(self) -> float:
        """Distance between the fingers [m]."""
        return max(0.0, float(self.data.ten_length[self._tendon]))

    @property
    def gripper_force_n(self) -> float:
        """Force of the gripper servo [N] (negative = closing)."""
        return float(self.data.actuator_force[self._gripper_act])

    def step(self, arm_torque_nm: np.ndarray, gripper_closed: bool) -> None:
        """Apply the arm torques and the gripper command, advance physics by one timestep."""
        self.data.ctrl[self._arm_act] = arm_torque_nm
        goal = self._closed_width if gripper_closed else self._open_width
        if goal > self.gripper_width_cmd_m:  # opening starts from the fingers, not from a squeeze
            self.gripper_width_cmd_m = max(self.gripper_width_cmd_m, self.gripper_width_m)
        change = min(self._width_step, max(-self._width_step, goal - self.gripper_width_cmd_m))
        self.gripper_width_cmd_m += change
        self.data.ctrl[self._gripper_act] = self.gripper_width_cmd_m
        mujoco.mj_step(self.model, self.data)
