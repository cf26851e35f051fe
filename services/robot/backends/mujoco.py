"""The simulated Panda in this process: MuJoCo physics, driven by a joint PD + inverse dynamics.

Each :meth:`MujocoBackend.command` is one control period: the PD (services/robot/controller.py)
turns the joint command into torques and the simulation (services/robot/sim.py) steps 1 ms. The
arm never faults on its own (its contacts are MuJoCo's); :meth:`start` places it at a configuration.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from common import panda
from services.robot.backends.base import ArmReading, RobotBackend
from services.robot.controller import JointPdController
from services.robot.params import RobotParams
from services.robot.sim import PandaSim


class MujocoBackend(RobotBackend):
    """PandaSim + JointPdController; ``sim`` is public for task scenes (their bodies, contacts)."""

    name = "mujoco"

    def __init__(self, params: RobotParams, scene: panda.SceneFn | None = None):
        self._params = params
        self._scene = scene
        self._arm_model = panda.load_pinocchio_arm()
        self.controller = JointPdController(panda.load_pinocchio(), params)
        self.sim: PandaSim | None = None

    @property
    def arm_model(self) -> pin.Model:
        return self._arm_model

    @property
    def q_arm(self) -> np.ndarray:
        return self.sim.q_arm.copy()

    def start(self, q_arm: np.ndarray | None) -> None:
        self.sim = PandaSim(self._params, self._scene, q_arm)

    def command(
        self, q_cmd: np.ndarray, dq_cmd: np.ndarray, ddq_cmd: np.ndarray, gripper_closed: bool
    ) -> None:
        sim = self.sim
        sim.step(
            self.controller.torque(sim.q_full, sim.dq_arm, q_cmd, dq_cmd, ddq_cmd), gripper_closed
        )

    def read(self) -> ArmReading:
        sim = self.sim
        return ArmReading(
            sim.q_arm.copy(), sim.tcp_position, sim.tcp_quaternion, sim.gripper_width_m
        )
