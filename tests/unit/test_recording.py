"""MCAP recordings without a router: retiming, the path comparison on the replay clock, the
sync's increments replayed when it took them."""

import pytest

from schemas.keys import SessionKeys
from schemas.messages import ArmIncrement, RobotState, RobotStatus, RobotTarget
from teleop.recording.compare import as_the_robot_host_took_them, compare_paths, sync_takes
from teleop.recording.read import read_recording
from teleop.recording.replay import ReplayClock, retime

KEYS = SessionKeys("rec")


def _state(seq, t_ns, y_m, source_ts_ns):
    return RobotState(
        session="rec",
        seq=seq,
        source_ts_ns=source_ts_ns,
        measured_ts_ns=t_ns,
        source_applied_ts_ns=t_ns,
        joint_positions_rad=[0.0] * 7,
        ee_position_m=(0.3, y_m, 0.5),
        ee_quaternion=(1.0, 0.0, 0.0, 0.0),
        gripper_width_m=0.08,
        status=RobotStatus.OK,
        engaged=True,
    )


def test_retime_maps_every_timestamp():
    state = _state(0, 2_000, 0.0, 1_000)
    out = RobotState.model_validate_json(
        retime(state.model_dump_json().encode(), lambda t: t + 10, "b")
    )
    assert (out.source_ts_ns, out.measured_ts_ns, out.source_applied_ts_ns) == (1_010, 2_010, 2_010)
    assert out.session == "b"
    assert retime(b"\x00garbage", lambda t: t + 5, None) == b"\x00garbage"


def test_compare_paths_aligns_on_the_replay_clock():
    """A replayed path 2 mm off in y, sampled at other instants, 7 s later: 2 mm, sources shared."""
    clock = ReplayClock(
        recorded_start_ns=10**18, epoch_start_ns=10**18 + 7 * 10**9, perf_start_ns=0
    )
    t_rec = [10**18 + k * 10_000_000 for k in range(100)]  # 100 Hz, 1 s, moving 0.1 m/s in y
    source = [t - t % 20_000_000 for t in t_rec]  # 50 Hz increments
    recorded = [
        _state(k, t, 0.1 * (t - t_rec[0]) / 1e9, s) for k, (t, s) in enumerate(zip(t_rec, source))
    ]
    replayed = [
        _state(
            k,
            clock.to_replay(t + 3_000_000),
            0.002 + 0.1 * (t + 3_000_000 - t_rec[0]) / 1e9,
            clock.to_replay(s),
        )
        for k, (t, s) in enumerate(zip(t_rec, source))
    ]
    result = compare_paths(recorded, replayed, clock)
    assert result.compared == 99  # the first recorded state is before the replayed path starts
    assert abs(result.max_deviation_m - 0.002) < 1e-9 and abs(result.rms_deviation_m - 0.002) < 1e-9
    assert result.shared_sources == 1.0
    assert abs(result.travel_m - 0.098) < 1e-9
    with pytest.raises(ValueError):
        compare_paths(recorded, [], clock)


def _write(path, messages):
    """An MCAP file of (key, model) pairs, as `teleop record` writes them
    (log time = publish time)."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        channels = {}
        for key, msg in messages:
            if key not in channels:
                channels[key] = writer.register_channel(
                    topic=key, message_encoding="json", schema_id=0
                )
            writer.add_message(
                channels[key],
                log_time=msg.publish_ts_ns,
                publish_time=msg.publish_ts_ns,
                data=msg.model_dump_json().encode(),
            )
        writer.finish()


def test_increments_are_replayed_when_the_recorded_sync_took_them(tmp_path):
    """Increments every 20 ms, taken 1 ms after they were sent, except #3 and #4, held up and
    taken together 11 ms after #4 was sent (the targets show #4 only); #0 came before the engage.
    Paced as the sync took them: each when it was taken less the typical 1 ms delivery (so the
    regular ones at their publish times), #3 with #4; #0 at its publish time."""
    ms = 1_000_000
    t0 = 10**18
    increments = [
        ArmIncrement(
            session="rec",
            seq=k,
            prev_seq=k - 1,
            source_ts_ns=t0 + 20 * k * ms,
            publish_ts_ns=t0 + 20 * k * ms + ms,
            wrist_position_m=(0.0, 0.0, 0.0),
            delta_p_m=(0.0, 0.0, 0.0),
            forearm_quaternion=(1.0, 0.0, 0.0, 0.0),
            delta_q=(1.0, 0.0, 0.0, 0.0),
        )
        for k in range(6)
    ]
    took = {1: 22, 2: 42, 4: 92, 5: 102}  # [ms] after t0: the tick whose target first showed it
    targets = []
    for t in range(10, 110):  # 1 kHz, engaged from 10 ms on, showing the newest increment taken
        newest = max((k for k, at in took.items() if at <= t), default=None)
        targets.append(
            RobotTarget(
                session="rec",
                seq=t,
                publish_ts_ns=t0 + t * ms,
                position_m=(0.3, 0.0, 0.5),
                quaternion=(1.0, 0.0, 0.0, 0.0),
                gripper_closed=False,
                engaged=True,
                source_ts_ns=increments[newest].source_ts_ns if newest is not None else 0,
            )
        )
    path = tmp_path / "run.mcap"
    _write(
        path,
        sorted(
            [(KEYS.arm_increment, i) for i in increments]
            + [(KEYS.robot_target, t) for t in targets],
            key=lambda m: m[1].publish_ts_ns,
        ),
    )
    assert sync_takes(m.data for m in read_recording(path, include=["robot/target"])) == {
        increments[k].source_ts_ns: t0 + at * ms for k, at in took.items()
    }
    paced = as_the_robot_host_took_them(path, list(read_recording(path, include=["arm/increment"])))
    assert [(m.due_ns - t0) / ms for m in paced] == [1, 21, 41, 91, 91, 101]
    assert [m.data for m in paced] == [
        i.model_dump_json().encode() for i in increments
    ]  # unchanged, in order
