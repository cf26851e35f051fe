"""Robot backends: the arm under the bridge's control loop (base.py says what one provides).

``mujoco``: the simulated Panda in this process (mujoco.py). ``franka``: a Franka FR3 / Panda over
libfranka, through franky (franka.py), or franky-sim's simulated FR3 behind the same protocol.
"""

from __future__ import annotations

from services.robot.backends.base import RobotBackend
from services.robot.params import RobotParams

BACKENDS = ("mujoco", "franka")


def make_backend(
    name: str,
    params: RobotParams,
    scene=None,
    robot_ip: str | None = None,
    allow_non_realtime: bool = False,
) -> RobotBackend:
    """The backend called ``name``, connected (``robot_ip``: the arm's FCI address, franka only)."""
    if name == "mujoco":
        from services.robot.backends.mujoco import MujocoBackend

        return MujocoBackend(params, scene)
    if name == "franka":
        if robot_ip is None:
            raise ValueError("the franka backend needs the arm's address (--robot-ip)")
        if scene is not None:
            raise ValueError("task scenes exist only in the MuJoCo backend's world")
        from services.robot.backends.franka import FrankaBackend  # imports franky (libfranka)

        return FrankaBackend(params, robot_ip, allow_non_realtime)
    raise ValueError(f"unknown backend {name!r}; choose from {', '.join(BACKENDS)}")
