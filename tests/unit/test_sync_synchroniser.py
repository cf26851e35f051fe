"""The synchroniser without the network: clutch, latching, holds, gripper, stream bookkeeping."""

import logging

import numpy as np
import pytest

from schemas.messages import ArmIncrement, Command, CommandKind, GripState, RobotState, RobotStatus
from services.sync.clutch import ClutchState
from services.sync.filters.paper import PaperFilter
from services.sync.smoother import make_smoother
from services.sync.synchroniser import Synchroniser
from teleop.bench.filters import make_increments

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
ROBOT_P = (0.45, 0.05, 0.35)
ROBOT_Q = (0.0, 1.0, 0.0, 0.0)


def robot_state(p=ROBOT_P, q=ROBOT_Q) -> RobotState:
    return RobotState(
        session="t",
        seq=0,
        source_ts_ns=T0,
        measured_ts_ns=T0,
        joint_positions_rad=[0.0] * 7,
        ee_position_m=p,
        ee_quaternion=q,
        gripper_width_m=0.08,
        status=RobotStatus.NOT_ENGAGED,
        engaged=False,
    )


def command(kind: CommandKind) -> Command:
    return Command(session="t", seq=0, source_ts_ns=T0, kind=kind)


def line(n_move, n_rest=0, dy_m=0.002, first_seq=0, t0=T0, x0_m=0.3):
    """One increment chain: the wrist moves dy_m per 50 Hz sample along +y, then rests (the IMU
    keeps streaming)."""
    y = dy_m * np.minimum(np.arange(n_move + n_rest), n_move - 1)
    p = np.column_stack([np.full(len(y), x0_m), y, np.zeros(len(y))])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(y), 1))
    return make_increments(p, q, t0 + 20 * MS * np.arange(len(y)), session="t", first_seq=first_seq)


class Clock:
    """Runs the check (every 4th tick) and control loops in virtual time, 1 ms per tick."""

    def __init__(self, sync: Synchroniser):
        self.sync, self.now, self.targets = sync, T0, []

    def run(self, ms: int):
        for _ in range(ms):
            self.now += MS
            if (self.now // MS) % 4 == 0:
                self.sync.check()
            self.targets.append(self.sync.control(self.now))
        return self.targets[-1]

    def deliver(self, increments, period_ms=20):
        for inc in increments:
            self.sync.push_increment(inc, self.now)
            self.run(period_ms)


@pytest.fixture(params=["paper", "best"])
def sync(request):
    return Synchroniser(make_smoother(request.param))


def test_starts_disengaged_following_the_robot(sync):
    clock = Clock(sync)
    assert clock.run(5) is None, "nothing to publish before any robot pose"
    sync.set_robot_state(robot_state())
    target = clock.run(5)
    assert target.position_m == ROBOT_P and target.quaternion == ROBOT_Q
    assert not target.engaged and not target.gripper_closed
    clock.deliver(line(5))
    assert clock.run(5).position_m == ROBOT_P, "increments do not move a disengaged target"


def test_engage_waits_for_a_robot_pose_then_latches_it_without_a_jump(sync):
    clock = Clock(sync)
    increments = line(33)
    clock.deliver(increments[:3])
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    clock.run(10)
    assert sync.clutch.state is ClutchState.PENDING
    assert clock.targets[-1] is None
    sync.set_robot_state(robot_state())
    target = clock.run(4)  # one check period
    assert target.engaged and target.position_m == ROBOT_P and target.quaternion == ROBOT_Q
    clock.deliver(increments[3:])
    p = np.array([t.position_m for t in clock.targets if t is not None and t.engaged])
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() < 0.0025, (
        "no jump, only the 2 mm steps of the arm"
    )
    assert p[-1][1] - ROBOT_P[1] > 0.03, "the target follows the wrist along +y"


def test_engage_before_any_increment_uses_the_first_one_as_reference(sync):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    assert clock.run(10).position_m == ROBOT_P
    # best averages over ~1 s at rest, and its constant-acceleration model takes ~4-5 s to settle
    # after a stop as abrupt as this one (a hand brakes over ~0.1 s)
    clock.deliver(line(20, n_rest=250))
    moved = np.array(clock.run(300).position_m) - ROBOT_P
    np.testing.assert_allclose(moved, [0.0, 19 * 0.002, 0.0], atol=1e-6)


def test_motion_sampled_before_the_engage_instant_does_not_move_the_robot(sync):
    """The increments of the arm moving into position arrive after the ENGAGE (their path is
    longer): they were sampled before it, so they only set the reference."""
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    moving_in = line(15, dy_m=0.004)  # sampled at T0 .. T0 + 280 ms
    engage_ts = T0 + 300 * MS
    sync.push_command(
        Command(session="t", seq=0, source_ts_ns=engage_ts, kind=CommandKind.ENGAGE), clock.now
    )
    clock.run(8)
    clock.deliver(moving_in)  # arriving late, after the engage
    assert sync.engaged
    engaged = [t for t in clock.targets if t is not None and t.engaged]
    assert engaged and all(t.position_m == ROBOT_P for t in engaged), "still at p_R0"
    y_in = 14 * 0.004
    after = line(
        20, n_rest=100, first_seq=15, t0=engage_ts, x0_m=0.3
    )  # then moves 19 × 2 mm along +y
    for k, inc in enumerate(after):  # the chain continues from where the arm moved in to
        p = (inc.wrist_position_m[0], inc.wrist_position_m[1] + y_in, inc.wrist_position_m[2])
        after[k] = inc.model_copy(
            update={"wrist_position_m": p, "prev_seq": 14 if k == 0 else inc.prev_seq}
        )
    clock.deliver(after)
    moved = np.array(clock.run(300).position_m) - ROBOT_P
    # Not the 56 mm of moving in; best's reference is an estimate over the samples around the
    # engage, which this abrupt stop (0.2 m/s to 0 in one sample) biases by about a millimetre.
    np.testing.assert_allclose(moved, [0.0, 19 * 0.002, 0.0], atol=2e-3)


def test_an_engage_from_a_clock_far_ahead_waits_at_most_engage_wait_s(sync):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    sync.push_command(
        Command(session="t", seq=0, source_ts_ns=T0 + 3600 * 10**9, kind=CommandKind.ENGAGE),
        clock.now,
    )
    clock.deliver(line(60, n_rest=120))  # 1.2 s of motion along +y, then rest
    moved = np.array(clock.run(300).position_m) - ROBOT_P
    assert 0.005 < moved[1] < 59 * 0.002, "engaged after the wait, on the motion since"


def test_disengage_holds_and_reengage_latches_from_the_robot_again(sync):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    clock.run(4)
    increments = line(30)
    clock.deliver(increments[:20])
    sync.push_command(command(CommandKind.DISENGAGE), clock.now)
    held = clock.run(4)
    assert not held.engaged
    clock.deliver(increments[20:])
    assert clock.run(50) == held, "the target holds while disengaged"
    moved_robot = (0.50, 0.10, 0.30)  # the robot is elsewhere now
    sync.set_robot_state(robot_state(p=moved_robot))
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    target = clock.run(4)
    assert target.engaged and target.position_m == moved_robot


def test_estop_refuses_engage_until_reset(sync):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    for kind in (CommandKind.ENGAGE, CommandKind.ESTOP, CommandKind.ENGAGE):
        sync.push_command(command(kind), clock.now)
    assert not clock.run(8).engaged and sync.clutch.state is ClutchState.ESTOPPED
    sync.push_command(command(CommandKind.CALIBRATE), clock.now)  # not ours: ignored
    sync.push_command(command(CommandKind.RESET), clock.now)
    assert not clock.run(8).engaged and sync.clutch.state is ClutchState.DISENGAGED
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    assert clock.run(8).engaged
    assert sync.counts["commands"] == 5


def test_gripper_follows_the_grip_state_and_holds_when_it_stops(sync, caplog):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    increments = line(200)
    assert not clock.run(1).gripper_closed, "open before any grasp decision"
    sync.set_grip(
        GripState(session="t", seq=0, source_ts_ns=T0, probability=0.9, closed=True), clock.now
    )
    clock.deliver(increments[:20])  # 400 ms of arm motion
    assert clock.targets[-1].gripper_closed
    assert sync.counters()["grip_stale_episodes"] == 0
    with caplog.at_level(logging.WARNING, logger="sync"):
        clock.deliver(increments[20:100])  # the grasp decisions stopped, the arm goes on
        assert all(t.gripper_closed for t in clock.targets[-1600:]), (
            "a stopped decision stream must not release"
        )
    assert sync.counters()["grip_stale_episodes"] == 1, (
        "counted once, while the arm's increments came"
    )
    assert "grasp decisions stopped" in caplog.text
    sync.set_grip(
        GripState(session="t", seq=1, source_ts_ns=T0, probability=0.1, closed=False), clock.now
    )
    assert not clock.run(1).gripper_closed
    assert not clock.run(2000).gripper_closed, "both streams stopped: held open"
    assert sync.counters()["grip_stale_episodes"] == 1, (
        "the operator gone (no increments either) is no fault"
    )


def test_release_opens_a_held_gripper_until_the_next_grasp_decision(sync):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    sync.set_grip(
        GripState(session="t", seq=0, source_ts_ns=T0, probability=0.9, closed=True), clock.now
    )
    assert clock.run(1000).gripper_closed, "held closed: the decisions stopped"
    sync.push_command(command(CommandKind.RELEASE), clock.now)
    assert not clock.run(4).gripper_closed and not clock.run(2000).gripper_closed
    assert (
        sync.counters()["releases"] == 1 and sync.clutch.state is ClutchState.DISENGAGED
    )  # the clutch untouched
    sync.set_grip(
        GripState(session="t", seq=1, source_ts_ns=T0, probability=0.9, closed=True), clock.now
    )
    assert clock.run(1).gripper_closed, "the next grasp decision rules again"


def test_stream_bookkeeping_drops_duplicates_and_counts_gaps_and_lateness():
    sync = Synchroniser(make_smoother("paper"))
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    clock.run(4)
    inc = line(12, n_rest=10)
    # (increment, ms since the previous arrival)
    schedule = [
        (0, 0),
        (1, 20),
        (2, 20),
        (3, 20),
        (4, 20),
        (4, 1),
        (4, 1),  # two duplicates
        (7, 20),
        (6, 1),  # 5 and 6 lost; 6 then arrives after 7: out of order
        (8, 60),  # late
        (9, 20),
        (10, 20),
        (11, 1),
    ]  # 11 bunched with 10: early
    for k, gap_ms in schedule:
        clock.run(gap_ms)
        sync.push_increment(inc[k], clock.now)
    clock.run(20)
    counts = sync.counters()
    assert counts["increments_received"] == 13
    assert counts["increments_duplicate"] == 2
    assert counts["increments_out_of_order"] == 1
    assert counts["increments_gap"] == 1 and counts["increments_lost"] == 2
    assert counts["increments_late"] == 1 and counts["increments_early"] == 1
    assert counts["increments_applied"] == 9  # 1-4 and 7-11; 0 is the engage reference
    clock.deliver(inc[12:])  # the arm rests: the paper's window flushes
    moved = np.array(clock.run(1).position_m) - ROBOT_P
    # Each applied increment moved 2 mm; 5 and 6 never counted: the paper keeps that offset.
    np.testing.assert_allclose(moved, [0.0, 9 * 0.002, 0.0], atol=1e-12)


def test_a_new_increment_chain_rereferences_without_a_jump(sync):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    clock.run(4)
    first = line(20, n_rest=10)
    clock.deliver(first)
    before = np.array(clock.run(200).position_m)
    # Recalibrated: a new chain (prev_seq -1) whose absolute wrist position is 10 cm elsewhere.
    second = line(1, n_rest=10, first_seq=100, t0=first[-1].source_ts_ns + 300 * MS, x0_m=0.4)
    clock.deliver(second)
    after = np.array(clock.run(200).position_m)
    assert np.linalg.norm(after - before) < 1e-3
    assert sync.stream.counts["restart"] == 1


def test_a_non_finite_target_is_never_published(sync):
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    clock.run(4)
    good = line(5)
    clock.deliver(good)
    last_good = clock.run(200)
    # A corrupt increment that skipped validation (e.g. a bug upstream of the bus).
    bad = ArmIncrement.model_construct(
        **{
            **good[-1].model_dump(),
            "seq": 5,
            "prev_seq": 4,
            "delta_p_m": (float("nan"),) * 3,
            "wrist_position_m": (float("nan"),) * 3,
        }
    )
    clock.deliver([bad])
    targets = [t for t in clock.targets if t is not None]
    assert all(np.all(np.isfinite(t.position_m + t.quaternion)) for t in targets)
    if isinstance(
        sync.smoother, PaperFilter
    ):  # it sums the NaN Δp: the clutch opens, the target holds
        assert (
            not clock.targets[-1].engaged and clock.targets[-1].position_m == last_good.position_m
        )
        assert sync.counts["non_finite"] >= 1
    else:  # best ignores a non-finite pose and follows the next good one
        clock.deliver(line(8)[6:])
        assert clock.targets[-1].engaged and sync.counts["non_finite"] == 0
        assert np.array(clock.run(1).position_m)[1] > last_good.position_m[1]


def test_best_filters_while_disengaged_and_references_the_filtered_pose():
    """Increments before the engage reach the filter (``track``): the reference is an average of
    them, not the newest noisy sample."""
    sync = Synchroniser(make_smoother("best"))
    clock = Clock(sync)
    sync.set_robot_state(robot_state())
    true_p = np.array([0.3, -0.1, 0.05])
    measured = true_p + np.random.default_rng(3).normal(0.0, 0.0015, (60, 3))
    increments = make_increments(
        measured, np.tile([1.0, 0.0, 0.0, 0.0], (60, 1)), T0 + 20 * MS * np.arange(60), session="t"
    )
    clock.deliver(increments)  # 1.2 s of a still arm, disengaged
    sync.push_command(command(CommandKind.ENGAGE), clock.now)
    assert clock.run(8).position_m == ROBOT_P
    reference = sync.smoother.reference_position_m
    single_sample_error_m = 0.0015 * np.sqrt(3)  # expected |error| of one sample
    assert np.linalg.norm(reference - true_p) < 0.6 * single_sample_error_m
