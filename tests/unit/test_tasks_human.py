"""The closed-loop operator (sim.human) in a toy loop, and its real recorded EMG (sim.recorded_emg).

The toy loop is a "robot" that follows the hand through a mapping the operator does not know
(a gain and a turn), late: no MuJoCo, no services, so each test takes a fraction of a second.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.task_layout import FreeMotionLayout
from sim.human import ClosedLoopOperator, OperatorParams, View, stylus, wrist
from tests.emg_data import myo_root


def _rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _run(
    operator: ClosedLoopOperator,
    mapping: np.ndarray,
    start_m: np.ndarray,
    lag_s: float = 0.1,
    duration_s: float = 20.0,
):
    """Step the toy loop at 100 Hz; the robot is where the mapped hand was ``lag_s`` ago, and
    stays where it was while the clutch is open. Returns the robot path."""
    path = operator.path
    dt = 0.01
    robot = start_m.copy()
    hand_prev = np.zeros(3)
    out = []
    for k in range(int(duration_s / dt)):
        t = k * dt
        hand = path.displacement(max(0.0, t - lag_s))[0]
        opened = [on for at, on in path.clutch if at <= t - lag_s]
        if not opened or opened[-1]:
            robot = robot + mapping @ (hand - hand_prev)
        hand_prev = hand
        out.append(robot.copy())
        operator.see(View(t, robot.copy(), 0.0, 0.08))
        operator.think(t + 0.12)
        if operator.finished and t > path.busy_until_s + 1.0:
            break
    return np.array(out)


def _one_waypoint(target_m) -> FreeMotionLayout:
    return FreeMotionLayout(np.array([target_m]), 0.025, ())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_operator_reaches_a_target_through_a_mapping_they_do_not_know(seed):
    start = np.array([0.3, 0.0, 0.5])
    target = np.array([0.35, 0.25, 0.40])
    operator = ClosedLoopOperator(
        _one_waypoint(target), wrist(), start, np.random.default_rng(seed)
    )
    mapping = 1.15 * _rotation_z(np.radians(8.0))  # the interface is not what they believe
    robot = _run(operator, mapping, start)
    assert operator.finished
    assert np.linalg.norm(robot[-1] - target) < 0.025
    kinds = [s.kind for s in operator.path.strokes]
    assert kinds[0] == "primary" and "correction" in kinds  # the first reach misses: they correct


def test_the_belief_moves_towards_the_mapping_seen():
    start = np.array([0.3, 0.0, 0.5])
    mapping = 1.3 * _rotation_z(np.radians(10.0))
    layout = FreeMotionLayout(
        np.array([[0.45, 0.2, 0.45], [0.3, -0.2, 0.5], [0.45, 0.0, 0.35]]), 0.025, ()
    )
    operator = ClosedLoopOperator(
        layout,
        wrist(OperatorParams(belief_gain_error=0.0, belief_rotation_error_rad=0.0)),
        start,
        np.random.default_rng(4),
    )
    _run(operator, mapping, start, duration_s=30.0)
    assert operator.finished
    assert operator.gain > 1.1 and operator.turn_rad > np.radians(3.0)


def test_a_stylus_at_low_scale_indexes_when_the_target_is_beyond_its_workspace():
    start = np.array([0.3, 0.0, 0.5])
    target = np.array(
        [0.3, 0.35, 0.5]
    )  # 35 cm at scale 2: 175 mm of stylus, more than its 80 mm radius
    operator = ClosedLoopOperator(
        _one_waypoint(target), stylus(2.0), start, np.random.default_rng(0)
    )
    robot = _run(operator, 2.0 * np.eye(3), start, duration_s=30.0)
    assert operator.indexings >= 2
    assert [on for _, on in operator.path.clutch][:2] == [False, True]
    assert np.linalg.norm(robot[-1] - target) < 0.025
    assert operator.finished


def test_a_stylus_at_the_papers_scale_never_needs_to_index():
    start = np.array([0.3, 0.0, 0.5])
    operator = ClosedLoopOperator(
        _one_waypoint([0.3, 0.35, 0.5]), stylus(100.0), start, np.random.default_rng(0)
    )
    _run(operator, 100.0 * np.eye(3), start)
    assert operator.finished and operator.indexings == 0


def test_recorded_emg_squeezes_are_real_fist_activity():
    myo_root()  # skips without the shared recordings
    from sim.recorded_emg import RecordedEmg

    emg = RecordedEmg(np.random.default_rng(0))
    intent = np.zeros(2000, dtype=bool)
    intent[1000:] = True
    samples = emg.generate(intent).astype(float)
    rest_mav, fist_mav = np.abs(samples[:1000]).mean(), np.abs(samples[1000:]).mean()
    assert fist_mav > 3 * rest_mav  # real squeezes: several times the resting activity
    again = RecordedEmg(np.random.default_rng(0)).generate(intent)
    assert np.array_equal(again, samples.astype(np.int8))  # a trial's EMG follows its seed


def test_the_operator_squeezes_with_a_development_participant_of_the_grasp_split():
    from sim.recorded_emg import DEVELOPMENT_PARTICIPANT
    from teleop.emg.splits import split_of

    assert split_of(DEVELOPMENT_PARTICIPANT) == "development"
