"""The Panda's URDF in rerun, posed from RobotState joint positions."""

from __future__ import annotations

import warnings

import rerun as rr

from common import panda
from services.viewer import layout


class RobotModel:
    """Logs the robot's URDF once (meshes + static transforms), then one transform per joint."""

    def __init__(self) -> None:
        self._tree = rr.urdf.UrdfTree.from_file_path(
            panda.viewer_urdf_path(), entity_path_prefix=layout.WORLD
        )
        self._tree.log_urdf_to_recording()
        by_name = {j.name: j for j in self._tree.joints()}
        self._arm = [by_name[name] for name in panda.ARM_JOINTS]
        self._fingers = [by_name[name] for name in panda.FINGER_JOINTS]

    def log_pose(self, q_arm: list[float], gripper_width_m: float) -> None:
        """Pose the model: 7 arm joints [rad] and the gripper opening [m]
        (each finger takes half)."""
        finger = gripper_width_m / 2.0
        with warnings.catch_warnings():  # clamping a finger at its limit is expected, not news
            warnings.simplefilter("ignore", UserWarning)
            for joint, value in [*zip(self._arm, q_arm), *((f, finger) for f in self._fingers)]:
                rr.log(f"{layout.ROBOT_JOINTS}/{joint.name}", joint.compute_transform(value))
