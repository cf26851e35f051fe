"""What the robot bridge needs from an arm: the interface every robot backend implements.

LeRobot-like: a backend is connected when constructed, started at a configuration, and then, each
control period [``CONTROL_PERIOD_S``], given the joint command the IK made (positions, velocities,
accelerations of the 7 arm joints, the gripper's decision) and read for the measured state. The
governor, the IK and every safety path of :class:`~services.robot.core.RobotCore` run above it,
the same for every backend; a backend adds only what its arm does on its own: a fault (a reflex,
a broken connection) that stops it, and recovery from one when the operator resets.

Frames: the base frame Σ_MB of the arm (its ``link0``), metres; quaternions (w, x, y, z); joint
positions [rad] in the arm's joint order.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True, slots=True)
class BackendFault:
    """The arm stopped by itself: what it said (e.g. libfranka's reflex and its error flags)."""

    reason: str


@dataclass(slots=True)
class ArmReading:
    """The measured state of the arm at one instant."""

    joint_positions_rad: np.ndarray  # (7,)
    tcp_position_m: np.ndarray  # Σ_MB, (3,)
    tcp_quaternion: np.ndarray  # (w, x, y, z)
    gripper_width_m: float


class RobotBackend(ABC):
    """One arm (simulated or real) under the bridge's control loop."""

    #: ``--backend`` name
    name: str

    @property
    @abstractmethod
    def arm_model(self) -> pin.Model:
        """The arm's kinematic model for the IK: 7 revolute joints (fingers locked),
        a ``tcp`` frame."""

    @property
    @abstractmethod
    def q_arm(self) -> np.ndarray:
        """Measured joint positions [rad], (7,) (a copy)."""

    @abstractmethod
    def start(self, q_arm: np.ndarray | None) -> None:
        """Bring the arm to ``q_arm`` [rad] before the control loop starts (None: where it is, or
        the backend's home), then hold it there."""

    @abstractmethod
    def command(
        self, q_cmd: np.ndarray, dq_cmd: np.ndarray, ddq_cmd: np.ndarray, gripper_closed: bool
    ) -> None:
        """This control period's joint command [rad, rad/s, rad/s²] and gripper decision."""

    @abstractmethod
    def read(self) -> ArmReading:
        """The measured state now."""

    @property
    def fault(self) -> BackendFault | None:
        """Why the arm stopped by itself, until :meth:`recover` succeeds;
        None while it is under control."""
        return None

    def recover(self) -> bool:
        """Clear a fault (the operator's reset, never on its own) and hold where the arm now is;
        True if it is under control again."""
        return self.fault is None

    def close(self) -> None:
        """Stop commanding the arm (it holds by its own brakes / controller) and disconnect."""
        return  # an optional hook: a no-op unless a subclass overrides it
