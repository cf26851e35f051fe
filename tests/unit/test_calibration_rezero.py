"""Re-zero: the pipeline removes heading drift in the reference pose and restarts the increment
chain."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.quaternion import from_rotation
from schemas.messages import Band
from services.kinematics.alignment import ArmAlignment, BandAlignment, yaw_quaternion
from services.kinematics.pipeline import KinematicsPipeline

ARM = ArmModel()


MOUNT = from_rotation(Rotation.from_euler("x", 20, degrees=True))


def aligned(heading_u: float, heading_f: float) -> ArmAlignment:
    """The exact alignment of bands with these heading offsets, the forearm band turned 20°."""
    return ArmAlignment(
        BandAlignment(yaw_quaternion(-heading_u)), BandAlignment(yaw_quaternion(-heading_f), MOUNT)
    )


def measured(heading_deg: float, pose: Rotation, mount=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    return from_rotation(
        Rotation.from_euler("z", heading_deg, degrees=True)
        * pose
        * Rotation.from_quat(mount, scalar_first=True)
    )


def feed(
    pipeline,
    t0_s: float,
    seconds: float,
    heading_u: float,
    heading_f: float,
    pose: Rotation = Rotation.identity(),
) -> list:
    """Both bands at 50 Hz, same timestamps, both segments in ``pose``; returns the increments."""
    out = []
    for k in range(int(round(seconds * 50))):
        ts = int((t0_s + k / 50) * 1e9)
        pipeline.add_sample(Band.UPPER, ts, measured(heading_u, pose))
        out += pipeline.add_sample(Band.FOREARM, ts, measured(heading_f, pose, MOUNT))
    return out


def test_rezero_removes_the_drift_without_a_jump():
    pipeline = KinematicsPipeline(ARM, alignment=aligned(10.0, -5.0))
    first = feed(pipeline, 0.0, 1.0, 10.0, -5.0)
    assert first[0].first and np.allclose(first[-1].wrist_position_m, [0.55, 0, 0], atol=1e-9)
    # Minutes later the headings have drifted by +4° and -3°: the reference pose looks turned.
    drifted = feed(pipeline, 300.0, 0.5, 14.0, -2.0)
    assert abs(drifted[-1].wrist_position_m[1]) > 0.02
    assert pipeline.request_rezero()
    during = feed(pipeline, 301.0, 0.6, 14.0, -2.0)
    restart = [i for i, inc in enumerate(during) if inc.first]
    assert len(restart) == 1 and restart[0] >= 24  # increments kept flowing for the 0.5 s window
    assert np.allclose(during[restart[0]].delta_p_m, 0.0) and np.allclose(
        during[-1].wrist_position_m, [0.55, 0, 0], atol=1e-9
    )
    result = pipeline.last_rezero
    assert result.applied and (result.delta_upper_deg, result.delta_forearm_deg) == pytest.approx(
        (4.0, 3.0), abs=1e-6
    )
    assert np.allclose(pipeline.alignment.forearm.mount, MOUNT)  # only the heading changed
    assert (
        pipeline.counters()["rezeros"] == 1
        and pipeline.counters()["last_rezero_forearm_mdeg"] == 3000
    )
    # The alignment in use is what a restarted kinematics process restores.
    assert np.allclose(
        pipeline.last_calibration.alignment.upper.frame, pipeline.alignment.upper.frame
    )


def test_rezero_is_refused_when_the_arm_is_not_forward_and_level():
    pipeline = KinematicsPipeline(ARM, alignment=aligned(0.0, 0.0))
    feed(pipeline, 0.0, 0.2, 0.0, 0.0)
    before = pipeline.alignment
    assert pipeline.request_rezero()
    raised = Rotation.from_euler("y", -40, degrees=True)
    incs = feed(pipeline, 1.0, 0.6, 3.0, 3.0, pose=raised)
    assert not pipeline.last_rezero.applied and "not level" in pipeline.last_rezero.refused
    assert pipeline.alignment is before and not any(i.first for i in incs)
    assert pipeline.counters()["rezeros_refused"] == 1
    assert pipeline.request_rezero()
    feed(pipeline, 2.0, 0.6, 60.0, 60.0)  # the arm points 60° to the side
    assert "exceed" in pipeline.last_rezero.refused


def test_rezero_before_the_first_calibration_is_ignored():
    pipeline = KinematicsPipeline(ARM)
    assert not pipeline.request_rezero()
    assert pipeline.counters()["rezeros_ignored"] == 1
