"""Robot bridge: RobotTarget stream -> safety governor -> IK -> simulated Franka Panda (MuJoCo).

Public API (what tools use): the control core and its parameters, the governor's goal, the task
scenes and their success monitors.
"""

from services.robot.backends import BACKENDS, make_backend
from services.robot.core import RobotCore
from services.robot.params import CONTROL_PERIOD_S, RobotParams
from services.robot.safety import Goal, goal_from_target
from services.robot.scenes import scene
from services.robot.tasks.detectors import make_monitor

__all__ = [
    "BACKENDS",
    "CONTROL_PERIOD_S",
    "Goal",
    "RobotCore",
    "RobotParams",
    "goal_from_target",
    "make_backend",
    "make_monitor",
    "scene",
]
