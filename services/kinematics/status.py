"""The kinematics service's status code (schemas.status.KinematicsStatus), from its pipeline."""

from __future__ import annotations

from schemas.status import KinematicsStatus
from services.kinematics.pipeline import KinematicsPipeline


def kinematics_status(pipeline: KinematicsPipeline, receiving: bool) -> KinematicsStatus:
    """``receiving``: band samples arrived since the last report."""
    if not receiving:
        return (
            KinematicsStatus.NOT_CALIBRATED
            if pipeline.alignment is None
            else KinematicsStatus.STALE_INPUT
        )
    if pipeline.calibration.collecting:
        return KinematicsStatus.CALIBRATING
    if pipeline.rezero.collecting:
        return KinematicsStatus.REZEROING
    return KinematicsStatus.TRACKING
