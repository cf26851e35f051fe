"""MCAP record/replay over a real router: the same bytes come back, with the original spacing."""

import time

import pytest
import zenoh

from common.bus import Bus
from common.zenoh_args import client_config
from schemas.keys import SessionKeys
from schemas.messages import ArmIncrement, Command, GripState, RobotState, RobotStatus, RobotTarget
from teleop.recording.compare import as_the_robot_host_took_them, compare_paths, sync_takes
from teleop.recording.read import read_recording
from teleop.recording.record import McapRecorder
from teleop.recording.replay import ReplayClock, replay, retime

KEYS = SessionKeys("rec")


def _grip(seq):
    return GripState(
        session="rec",
        seq=seq,
        source_ts_ns=time.time_ns(),
        probability=min(1.0, seq / 10),
        closed=seq > 5,
    )


def test_record_then_replay_reproduces_messages_and_timing(router_endpoint, zsession, tmp_path):
    path = tmp_path / "run.mcap"
    inputs_session = zenoh.open(
        client_config(router_endpoint)
    )  # grip and cmd on their own link, recorded once
    rec = McapRecorder(zsession, KEYS, path, inputs_session=inputs_session)
    publisher_session = zenoh.open(client_config(router_endpoint))
    bus = Bus(publisher_session, "tx")
    time.sleep(0.3)
    grip, cmd = bus.publisher(KEYS.grip), bus.publisher(KEYS.command)
    for i in range(10):
        grip.put(_grip(i))
        time.sleep(0.02)
    cmd.put(Command(session="rec", seq=0, source_ts_ns=time.time_ns(), kind="engage"))
    publisher_session.put(KEYS.grip, b"not json")  # recorded as is
    time.sleep(0.3)
    rec.close()
    inputs_session.close()
    messages = list(read_recording(path))
    assert [m.key for m in messages].count(KEYS.grip) == 11
    assert [m.key for m in messages].count(KEYS.command) == 1
    assert [m.key for m in read_recording(path, include=["cmd"])] == [KEYS.command]

    # Replay into another session and check content and spacing.
    got = []
    rx = Bus(zsession, "rx")
    rx.subscribe(
        SessionKeys("again").grip, GripState, lambda m, k: got.append((time.perf_counter(), m))
    )
    time.sleep(0.3)
    result = replay(
        publisher_session, read_recording(path, include=["grip"]), speed=1.0, to_session="again"
    )
    time.sleep(0.3)
    publisher_session.close()
    assert result.count == 11
    assert [m.seq for _, m in got] == list(range(10))  # the garbage payload is dropped by the bus
    assert rx.dropped[SessionKeys("again").grip] == 1
    assert all(m.session == "again" for _, m in got)
    span = got[-1][0] - got[0][0]
    assert 0.1 < span < 1.0  # 9 gaps of >= 20 ms were recorded; replay keeps them (loosely)
    # ... and the timestamps exactly: one clock maps them all, whatever the replay's jitter.
    recorded = [
        GripState.model_validate_json(m.data)
        for m in messages
        if m.key == KEYS.grip and m.data[:1] == b"{"
    ]
    offsets = {b.source_ts_ns - a.source_ts_ns for a, b in zip(recorded, (m for _, m in got))}
    assert offsets == {result.clock.to_replay(recorded[0].source_ts_ns) - recorded[0].source_ts_ns}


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


def test_a_truncated_recording_is_a_clear_error(tmp_path, zsession):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(zsession, KEYS, path)
    bus = Bus(zsession, "tx")
    time.sleep(0.2)
    pub = bus.publisher(KEYS.grip)
    for i in range(50):
        pub.put(_grip(i))
    time.sleep(0.3)
    rec.close()
    data = path.read_bytes()
    truncated = tmp_path / "cut.mcap"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.mcap"):
        list(read_recording(truncated))
    not_mcap = tmp_path / "x.mcap"
    not_mcap.write_bytes(b"hello")
    with pytest.raises(ValueError):
        list(read_recording(not_mcap))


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
