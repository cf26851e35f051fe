"""Every tunable of the kinematics service, with units, in one validated parameter set.

Lengths are of the operator's arm (paper eq. 1-2: l_U, l_F); times are of the bands' samples
(source time). Override any subset from a JSON or YAML file: ``python -m services.kinematics
--params my_params.yaml``; ``teleop params kinematics --yaml`` writes one to start from. The band
calibration file of ``teleop calibrate`` is an input, not a tunable: ``--calibration FILE``.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from common.arm_model import DEFAULT_FOREARM_M, DEFAULT_UPPER_ARM_M, ArmModel, ArmSide
from common.params import Params
from services.kinematics.alignment import ArmAlignment
from services.kinematics.pairing import DEFAULT_PAIR_WAIT_S
from services.kinematics.pipeline import KinematicsPipeline

#: A human arm segment [m]: anything outside is a typo (centimetres, millimetres).
Segment = Annotated[float, Field(gt=0.05, lt=1.0, allow_inf_nan=False)]
Duration = Annotated[float, Field(gt=0, le=60, allow_inf_nan=False)]


class KinematicsParams(Params):
    """Parameters of the kinematics service (units in each name)."""

    arm: ArmSide = Field(
        "right",
        description="the arm the bands are worn on; eq. (2), the reference pose and the "
        "calibrations are the same on both (segment x distal, z up in the reference pose: "
        "docs/calibration.md), a calibration file must be of this arm",
    )
    upper_arm_m: Segment = Field(
        DEFAULT_UPPER_ARM_M, description="upper arm length l_U, shoulder to elbow [m]"
    )
    forearm_m: Segment = Field(
        DEFAULT_FOREARM_M, description="forearm length l_F, elbow to wrist [m]"
    )
    calibration_s: Duration = Field(
        1.0,
        description="reference-pose samples averaged for "
        "the band offsets at start-up and on CALIBRATE [s]",
    )
    rezero_s: Duration = Field(
        0.5, description="reference-pose samples averaged by a re-zero (Command REZERO) [s]"
    )
    pair_wait_s: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = Field(
        DEFAULT_PAIR_WAIT_S,
        description="longest wait for the upper-arm sample of a forearm sample, in source "
        "time [s]; 0: never wait (hold the newest)",
    )
    shoulder_rise_m_per_deg: Annotated[float, Field(ge=0, le=3e-3, allow_inf_nan=False)] = Field(
        0.0,
        description="the shoulder model's rise per degree of upper-arm elevation "
        "(services.kinematics.shoulder; a population figure: DEFAULT_RISE_M_PER_DEG) [m/deg]; "
        "0: the paper's fixed shoulder (teleop up turns the model on with the best filter)",
    )
    max_gap_s: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = Field(
        0.1,
        description="the upper-arm samples that pair a forearm sample lie "
        "within this of its time [s] (none: it is dropped as unpaired)",
    )

    def pipeline(self, alignment: ArmAlignment | None = None) -> KinematicsPipeline:
        """The pipeline these parameters describe (``alignment``: from a calibration file)."""
        return KinematicsPipeline(
            ArmModel(self.upper_arm_m, self.forearm_m),
            calibration_s=self.calibration_s,
            pair_wait_s=self.pair_wait_s,
            max_gap_s=self.max_gap_s,
            alignment=alignment,
            rezero_s=self.rezero_s,
            shoulder_rise_m_per_deg=self.shoulder_rise_m_per_deg,
        )
