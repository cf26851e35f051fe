"""What makes recovery from faults possible, piece by piece, in this process (the fault bench checks
them together; the restarted processes: tests/integration/test_faults_recovery.py):

- the state files a restarted process reads; a saved calibration restored, a damaged one refused;
- sync opens the clutch when the robot it drives is lost or replaced;
- an impairment's update and control spec (``control=1``), also per key;
- the fault bench's measurements (speed per robot process, offset at rest, paper filter offline).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import zenoh

from common.arm_model import ArmModel
from common.impair import ImpairedLink, Impairment
from common.quaternion import multiply
from common.service import STATE_DIR_ENV, ServiceContext
from schemas.messages import (
    ArmIncrement,
    Band,
    Command,
    CommandKind,
    RobotState,
    RobotStatus,
)
from services.kinematics.calibration import CalibrationResult
from services.kinematics.pipeline import KinematicsPipeline
from services.sync.filters.best import BestFilter
from services.sync.synchroniser import Synchroniser
from teleop.faults.checks import (
    max_speed_m_s,
    offset_at_rest_m,
    paper_filter_offsets_m,
    split_by_process,
)
from teleop.faults.operator import FaultPath
from teleop.faults.probe import RobotSamples
from teleop.stack import Stack

BENT_ARM = (
    np.array([0.9239, 0.0, 0.3827, 0.0]),
    np.array([0.7071, 0.0, -0.7071, 0.0]),
)  # not the reference


# -- state that outlives a process ----------------------------------------------------------------
def test_state_files_live_in_the_launchers_directory_and_only_there(tmp_path, monkeypatch):
    ctx = ServiceContext("kinematics", zenoh.Config(), "s1")
    monkeypatch.delenv(STATE_DIR_ENV, raising=False)
    ctx.save_state("x.json", "{}")
    assert ctx.load_state("x.json") is None  # no launcher: nothing kept, nothing found
    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path))
    ctx.save_state("x.json", '{"a": 1}')
    assert (tmp_path / "s1" / "kinematics" / "x.json").read_text() == '{"a": 1}'
    assert (
        ServiceContext("kinematics", zenoh.Config(), "s2").load_state("x.json") is None
    )  # per session
    assert ServiceContext("kinematics", zenoh.Config(), "s1").load_state("x.json") == '{"a": 1}'


def test_a_stack_gives_its_processes_a_fresh_state_directory_and_removes_it():
    a, b = Stack("s"), Stack("s")
    assert a.state_dir != b.state_dir and a.state_dir.is_dir()
    assert a.env[STATE_DIR_ENV] == str(a.state_dir)
    (a.state_dir / "f").write_text("x")
    a.stop()
    b.stop()
    assert not a.state_dir.exists() and not b.state_dir.exists()


def _calibrated_pipeline() -> KinematicsPipeline:
    pipeline = KinematicsPipeline(ArmModel(), calibration_s=0.2)
    yaw = np.array([np.cos(0.2), 0.0, 0.0, np.sin(0.2)])  # each band's unknown heading
    for i in range(20):
        ts = i * 20_000_000
        pipeline.add_sample(Band.UPPER, ts, multiply(yaw, [1.0, 0.0, 0.0, 0.0]))
        pipeline.add_sample(Band.FOREARM, ts, multiply(yaw, [1.0, 0.0, 0.0, 0.0]))
    assert pipeline.calibration.calibrated
    return pipeline


def test_a_restored_calibration_maps_samples_exactly_as_the_original():
    original = _calibrated_pipeline()
    text = json.dumps(original.last_calibration.to_json())
    restored = KinematicsPipeline(ArmModel(), calibration_s=0.2)
    restored.restore_calibration(CalibrationResult.from_json(json.loads(text)))
    assert not restored.calibration.collecting
    q_u, q_f = BENT_ARM
    a = original.calibration.correct(q_u, q_f)
    b = restored.calibration.correct(q_u, q_f)
    np.testing.assert_allclose(a, b, atol=1e-12)
    # Increments at once (no calibration window), and a new chain: the first has zero delta.
    restored.add_sample(Band.UPPER, 10**9, q_u)
    out = restored.add_sample(Band.FOREARM, 10**9, q_f) + restored.add_sample(
        Band.UPPER, 10**9 + 20_000_000, q_u
    )
    assert out and out[0].first and np.all(out[0].delta_p_m == 0)


@pytest.mark.parametrize(
    "bad",
    [
        '{"samples": 3}',
        "not json",
        json.dumps(
            {
                "samples": 1,
                "spread_deg": 0.1,
                "offset_upper": [2, 0, 0, 0],
                "offset_forearm": [1, 0, 0, 0],
            }
        ),
    ],
)
def test_a_damaged_saved_calibration_is_refused(bad):
    with pytest.raises((ValueError, KeyError, TypeError)):
        CalibrationResult.from_json(json.loads(bad))


# -- sync: the robot lost or replaced -------------------------------------------------------------
def _state(seq: int, p=(0.3, 0.0, 0.5)) -> RobotState:
    return RobotState(
        session="s",
        seq=seq,
        source_ts_ns=seq + 1,
        measured_ts_ns=seq + 1,
        joint_positions_rad=[0.0] * 7,
        ee_position_m=p,
        ee_quaternion=(0.0, 1.0, 0.0, 0.0),
        gripper_width_m=0.08,
        status=RobotStatus.OK,
        engaged=True,
    )


def _increment(seq: int, y: float, dy: float = 0.0) -> ArmIncrement:
    return ArmIncrement(
        session="s",
        seq=seq,
        source_ts_ns=10**18 + seq * 20_000_000,
        delta_p_m=(0.0, dy, 0.0),
        delta_q=(1.0, 0.0, 0.0, 0.0),
        wrist_position_m=(0.4, y, 0.0),
        forearm_quaternion=(1.0, 0.0, 0.0, 0.0),
        prev_seq=seq - 1,
    )


def test_sync_keeps_the_clutch_closed_while_the_same_robot_counts_on():
    sync = _engaged_sync()
    for seq in (101, 102, 102, 150):
        sync.set_robot_state(_state(seq))
    sync.check()
    assert sync.engaged


def _engaged_sync() -> Synchroniser:
    sync = Synchroniser(BestFilter())
    sync.set_robot_state(_state(100))
    sync.push_increment(_increment(0, 0.0), 0)
    sync.push_command(Command(session="s", seq=0, source_ts_ns=0, kind=CommandKind.ENGAGE), 0)
    sync.check()
    assert sync.engaged
    return sync


@pytest.mark.parametrize("how", ["liveliness", "seq_restart"])
def test_sync_opens_the_clutch_when_the_robot_is_lost_or_replaced(how):
    sync = _engaged_sync()
    held = sync.control(10**18)
    if how == "liveliness":
        sync.robot_lost("robot lost", 10**18)
    else:
        sync.set_robot_state(_state(0, p=(0.5, 0.2, 0.3)))  # a new process, at its home pose
    sync.check()
    assert not sync.engaged
    target = sync.control(10**18 + 10**6)
    assert not target.engaged and target.position_m == held.position_m  # holds, never chases
    sync.push_command(Command(session="s", seq=1, source_ts_ns=0, kind=CommandKind.ENGAGE), 0)
    sync.check()
    assert sync.engaged  # the operator engages again, from the new robot's pose


# -- impairment changed while running -------------------------------------------------------------
def test_an_update_applies_to_the_next_puts_of_the_keys_it_names():
    now = [0]
    link = ImpairedLink(Impairment(control=True), clock_ns=lambda: now[0])
    out = {"imu": [], "inc": []}
    imu = link.wrap("teleop/s/imu/upper", lambda p: out["imu"].append(p))
    inc = link.wrap("teleop/s/arm/increment", lambda p: out["inc"].append(p))
    for send in (imu, inc):
        send(b"before")
    link.update(Impairment(loss=1.0, keys=("teleop/*/arm/increment",)))
    for send in (imu, inc):
        send(b"during")
    link.update(Impairment())
    for send in (imu, inc):
        send(b"after")
    assert out == {"imu": [b"before", b"during", b"after"], "inc": [b"before", b"after"]}
    assert link.spec.keys == Impairment().keys  # which publishers are wrapped never changes


def test_control_spec_round_trips_and_needs_a_boolean():
    assert Impairment.parse(str(Impairment(loss=0.1, control=True))) == Impairment(
        loss=0.1, control=True
    )
    with pytest.raises(ValueError, match="control"):
        Impairment.parse("control=yes")


# -- the bench's measurements --------------------------------------------------------------------
def _samples(t_s, p, seq=None, engaged=True, lag_s=0.0) -> RobotSamples:
    """Robot states derived from the operator samples at ``t_s``, measured ``lag_s`` later."""
    source = (np.asarray(t_s) * 1e9).astype(np.int64)
    n = len(source)
    return RobotSamples(
        source + int(lag_s * 1e9),
        np.asarray(p, dtype=float),
        np.zeros(n, int),
        np.full(n, engaged),
        np.arange(n) if seq is None else np.asarray(seq),
        source,
    )


def test_speed_is_measured_per_robot_process_over_a_few_periods():
    t = np.arange(0.0, 1.0, 0.01)
    p = np.column_stack([0.2 * t, 0 * t, 0 * t])  # 0.2 m/s
    p[50:] += [0.0, 0.3, 0.0]  # a new process at another pose: not a motion
    seq = np.r_[np.arange(50), np.arange(50)]
    assert max_speed_m_s(_samples(t, p, seq)) == pytest.approx(0.2, rel=1e-6)
    assert len(split_by_process(_samples(t, p, seq))) == 2
    assert max_speed_m_s(_samples(t, p)) > 5.0  # the same jump within one process is one


def test_offset_at_rest_compares_displacements_since_the_engage():
    t = np.arange(0.0, 3.0, 0.01)
    human = np.column_stack([0 * t, 0.08 * np.clip(t - 1, 0, 1), 0 * t])
    robot = human + [0.3, 0.0, 0.5] + np.column_stack([0 * t, 0.002 * (t > 2.5), 0 * t])
    offset = offset_at_rest_m(
        (t * 1e9).astype(np.int64), human, _samples(t, robot), 0, int(2.99e9), window_s=0.2
    )
    np.testing.assert_allclose(offset, [0.0, 0.002, 0.0], atol=1e-9)


def test_an_operator_behind_its_script_is_no_offset():
    # The operator's samples reach the robot 0.5 s late (a loaded machine): at the end of the hold
    # in operator time the robot, by the wall clock, has just finished the move.
    t = np.arange(0.0, 3.0, 0.01)
    human = np.column_stack([0 * t, 0.08 * np.clip(t - 1, 0, 1), 0 * t])
    robot = _samples(t, human + [0.3, 0.0, 0.5], lag_s=0.5)
    at = int(2.2e9)  # operator time, 1.2 s into the hold
    offset = offset_at_rest_m((t * 1e9).astype(np.int64), human, robot, 0, at, window_s=0.2)
    np.testing.assert_allclose(offset, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="derives from"):  # nothing derives from samples after 3 s
        offset_at_rest_m((t * 1e9).astype(np.int64), human, robot, 0, int(3.5e9), window_s=0.2)
    disengaged = _samples(t, human, engaged=False)
    with pytest.raises(ValueError):
        offset_at_rest_m((t * 1e9).astype(np.int64), human, disengaged, 0, at)


def test_the_paper_filter_offline_turns_a_lost_increment_into_an_offset():
    t_ns = 10**18 + np.arange(200) * 20_000_000
    y = 0.001 * np.minimum(
        np.arange(200), 180
    )  # 1 mm per increment, then a hold (flushes the window)
    incs = [
        (int(t) + 5_000_000, _increment(i, float(y[i]), float(y[i] - y[i - 1]) if i else 0.0))
        for i, t in enumerate(t_ns)
    ]
    truth_p = np.column_stack([np.full(200, 0.4), y, np.zeros(200)])
    engage, end = int(t_ns[10]) + 6_000_000, int(t_ns[-1])
    full = paper_filter_offsets_m(incs, engage, t_ns, truth_p, [end])[0]
    lossy = paper_filter_offsets_m(
        [e for e in incs if e[1].seq not in (50, 51, 52)], engage, t_ns, truth_p, [end]
    )[0]
    assert np.linalg.norm(full) < 1e-9
    assert lossy[1] == pytest.approx(-0.003, abs=1e-9)  # three lost millimetres stay lost


def test_the_fault_path_moves_between_holds_around_a_square():
    path = FaultPath(side_m=0.08, move_s=1.2, hold_s=1.8, lead_s=1.0)
    d = path.displacement(
        np.array(
            [0.0, path.move_end(0), path.hold_end(0) - 0.01, path.move_end(1), path.move_end(3)]
        )
    )
    np.testing.assert_allclose(
        d, [[0, 0, 0], [0, 0.08, 0], [0, 0.08, 0], [0, 0.08, 0.08], [0, 0, 0]], atol=1e-12
    )
    assert (
        path.next_move(path.move_start(2) - 0.01) == 2
        and path.next_move(path.move_start(2) + 0.01) == 3
    )
    j = path.next_hold(path.move_end(4) + 1.0)  # too little of hold 4 is left to re-engage in
    assert j == 5
