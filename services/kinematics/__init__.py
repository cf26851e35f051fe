"""Kinematics service: both bands' IMU samples -> arm pose increments (paper eq. 1-4).

Public API (what tools use): the pipeline, the band pairing, the calibration and re-zero models
and the calibration file.
"""

from services.kinematics import calibration_file
from services.kinematics.alignment import ArmAlignment, BandAlignment, yaw_quaternion
from services.kinematics.calibration import ReferencePoseCalibration, estimate_two_pose
from services.kinematics.pairing import DEFAULT_PAIR_WAIT_S, ImuPairer
from services.kinematics.pipeline import KinematicsPipeline
from services.kinematics.procedure import PROMPTS, GuidedCalibration, Step
from services.kinematics.rezero import RezeroWindow
from services.kinematics.shoulder import DEFAULT_RISE_M_PER_DEG

__all__ = [
    "DEFAULT_PAIR_WAIT_S",
    "DEFAULT_RISE_M_PER_DEG",
    "PROMPTS",
    "ArmAlignment",
    "BandAlignment",
    "GuidedCalibration",
    "ImuPairer",
    "KinematicsPipeline",
    "ReferencePoseCalibration",
    "RezeroWindow",
    "Step",
    "calibration_file",
    "estimate_two_pose",
    "yaw_quaternion",
]
