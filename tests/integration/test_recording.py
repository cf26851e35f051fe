"""MCAP record/replay over a real router: the same bytes come back, with the original spacing."""

import time

import pytest
import zenoh

from common.bus import Bus
from common.zenoh_args import client_config
from schemas.keys import SessionKeys
from schemas.messages import Command, GripState
from teleop.recording.read import read_recording
from teleop.recording.record import McapRecorder
from teleop.recording.replay import replay
from tests.unit.test_recording import KEYS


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
