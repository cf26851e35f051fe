"""MCAP record/replay over a real router: the same bytes come back, with the original spacing."""

import time

import pytest
import zenoh

from common.bus import Bus
from common.zenoh_args import client_config
from schemas.keys import SessionKeys
from schemas.messages import Command, GripState
from teleop.recording import McapRecorder, read_recording, replay, retime

KEYS = SessionKeys("rec")


def _grip(seq):
    return GripState(session="rec", seq=seq, source_ts_ns=time.time_ns(), probability=min(1.0, seq / 10), closed=seq > 5)


def test_record_then_replay_reproduces_messages_and_timing(router_endpoint, zsession, tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(zsession, KEYS, path)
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
    messages = list(read_recording(path))
    assert [m.key for m in messages].count(KEYS.grip) == 11
    assert [m.key for m in messages].count(KEYS.command) == 1
    assert [m.key for m in read_recording(path, include=["cmd"])] == [KEYS.command]

    # Replay into another session and check content and spacing.
    got = []
    rx = Bus(zsession, "rx")
    rx.subscribe(SessionKeys("again").grip, GripState, lambda m, k: got.append((time.perf_counter(), m)))
    time.sleep(0.3)
    n = replay(publisher_session, read_recording(path, include=["grip"]), speed=1.0, to_session="again")
    time.sleep(0.3)
    publisher_session.close()
    assert n == 11
    assert [m.seq for _, m in got] == list(range(10))  # the garbage payload is dropped by the bus
    assert rx.dropped[SessionKeys("again").grip] == 1
    assert all(m.session == "again" for _, m in got)
    span = got[-1][0] - got[0][0]
    assert 0.1 < span < 1.0  # 9 gaps of >= 20 ms were recorded; replay keeps them (loosely)


def test_retime_shifts_every_timestamp():
    msg = _grip(1)
    out = GripState.model_validate_json(retime(msg.model_dump_json().encode(), 1000, None))
    assert out.source_ts_ns == msg.source_ts_ns + 1000
    assert retime(b"\x00garbage", 5, None) == b"\x00garbage"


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
