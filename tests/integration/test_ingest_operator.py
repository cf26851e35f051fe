"""The virtual operator streaming whole scripts on a simulated clock (long simulations): eq. (2)
reproduced for every shape, the script's timeline, determinism given the seed."""

import numpy as np
import pytest

from schemas.messages import Band, CommandKind
from sim.paths import SHAPES
from sim.script import ENGAGE_TIMES_S, PATH_START_S
from sim.virtual import VirtualOperator, make_script
from tests.unit.test_ingest_operator import ARM


def run_device(device: VirtualOperator, until_s: float):
    """Drive a device on a simulated clock, waking at each due time like the node does."""
    clock = [0]
    device._clock = lambda: clock[0]
    device.connect()
    readings = []
    while clock[0] < until_s * 1e9:
        clock[0] = device.next_due_ns()
        readings.append((clock[0], device.read()))
    return readings


@pytest.mark.parametrize("shape", SHAPES)
def test_ik_reproduces_the_scripted_wrist_path_through_eq2(shape):
    """Profile ideal: the bands' quaternions put the wrist exactly where the script says."""
    device = VirtualOperator(make_script(ARM, shape), "ideal", seed=0)
    readings = run_device(device, PATH_START_S + device.script.path.duration_s + 0.5)
    samples = {band: {} for band in Band}
    for _, reading in readings:
        for s in reading.imu:
            samples[s.band][s.source_ts_ns] = s.quaternion
    stamps = sorted(samples[Band.UPPER])
    assert stamps == sorted(samples[Band.FOREARM])
    assert len(stamps) >= 50 * (PATH_START_S + device.script.path.duration_s)
    wrist = np.array(
        [ARM.wrist_position(samples[Band.UPPER][t], samples[Band.FOREARM][t]) for t in stamps]
    )
    expected = device.script.wrist_position(device.t_s(np.array(stamps)))
    assert np.max(np.abs(wrist - expected)) < 1e-9


def test_script_timeline_grip_and_engage():
    device = VirtualOperator(make_script(ARM, "square"), "ideal", seed=0)
    readings = run_device(device, 8.0)
    commands = [c for _, r in readings for c in r.commands]
    assert [c.kind for c in commands] == [CommandKind.ENGAGE] * 3
    assert [c.source_ts_ns / 1e9 for c in commands] == list(ENGAGE_TIMES_S)
    truth = [t for _, r in readings for t in r.truth]
    t = np.array([s.source_ts_ns for s in truth]) / 1e9
    assert np.allclose(np.diff(t), 0.01)  # 100 Hz
    grip = np.array([s.grip_intent for s in truth])
    assert (
        not grip[t < 2.5].any()
        and grip[(t >= 2.5) & (t < 4.5)].all()
        and not grip[(t >= 4.5) & (t < 8)].any()
    )
    wrist = np.array([s.wrist_position_m for s in truth])
    np.testing.assert_allclose(
        wrist[t < 4.5], np.tile([0.55, 0, 0], (int((t < 4.5).sum()), 1)), atol=1e-12
    )
    np.testing.assert_allclose(wrist[np.argmin(abs(t - 6.2))], device.script.start_m, atol=1e-12)
    intent = device.script.grip_intent(
        PATH_START_S + device.script.path.duration_s * np.array([0.2, 0.5, 0.8])
    )
    assert intent.tolist() == [False, True, False]  # squeeze in the middle third of the shape


def test_virtual_operator_is_deterministic_given_the_seed():
    def stream(seed):
        readings = run_device(
            VirtualOperator(make_script(ARM, "triangle"), "paper", seed=seed), 3.0
        )
        return [
            (when, s.band, s.source_ts_ns, tuple(s.quaternion))
            for when, r in readings
            for s in r.imu
        ]

    assert stream(1) == stream(1)
    assert stream(1) != stream(2)
