"""The typed bus over a real router: valid messages arrive, garbage is counted and dropped."""

import time

import zenoh

from common.bus import Bus
from common.zenoh_args import build_config, client_config
from schemas.keys import SessionKeys
from schemas.messages import GripState

KEYS = SessionKeys("bus_test")


def _wait(pred, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.02)
    return pred()


def test_valid_messages_arrive_and_garbage_is_dropped(router_endpoint, zsession):
    other = zenoh.open(client_config(router_endpoint))
    try:
        rx, tx = Bus(zsession, "rx"), Bus(other, "tx")
        got = []
        rx.subscribe(KEYS.grip, GripState, lambda m, k: got.append((m, k)))
        time.sleep(0.3)
        pub = tx.publisher(KEYS.grip)
        for i in range(3):
            pub.put(
                GripState(
                    session="bus_test",
                    seq=i,
                    source_ts_ns=time.time_ns(),
                    probability=0.9,
                    closed=True,
                )
            )
        for bad in (b"", b"\xff\xfe", b"{}", b'{"probability": NaN}', b"[" * 10000):
            other.put(KEYS.grip, bad)
        assert _wait(lambda: rx.dropped[KEYS.grip] == 5 and len(got) == 3)
        assert [m.seq for m, _ in got] == [0, 1, 2]
        assert all(k == KEYS.grip for _, k in got)
        assert got[0][0].publish_ts_ns >= got[0][0].source_ts_ns
    finally:
        other.close()


def test_a_failing_handler_is_counted_not_fatal(zsession):
    bus = Bus(zsession, "rx")

    def boom(msg, key):
        raise RuntimeError("handler bug")

    bus.subscribe(KEYS.grip, GripState, boom)
    got = []
    bus.subscribe(KEYS.grip, GripState, lambda m, k: got.append(m))
    time.sleep(0.2)
    bus.publisher(KEYS.grip).put(
        GripState(session="bus_test", seq=0, source_ts_ns=1, probability=0.1, closed=False)
    )
    assert _wait(lambda: len(got) == 1 and bus.dropped[KEYS.grip] == 1)


def test_cfg_flag_rejects_malformed_items():
    import pytest
    import typer

    with pytest.raises(typer.BadParameter):
        build_config(cfg=["no-colon"])
    with pytest.raises(typer.BadParameter):
        build_config(mode="satellite")
    conf = build_config(
        mode="client", connect=["tcp/127.0.0.1:1"], cfg=["scouting/multicast/enabled:false"]
    )
    assert conf.get_json("scouting/multicast/enabled") == "false"


def test_decode_is_strict_about_types_and_int64_range():
    bus = Bus(None, "rx")  # decode needs no session
    good = GripState(session="s", seq=1, source_ts_ns=2, probability=0.5, closed=True).model_dump()
    import json

    def enc(**change):
        return json.dumps({**good, **change}).encode()

    assert bus.decode(KEYS.grip, enc(), GripState) is not None
    assert bus.decode(KEYS.grip, enc(probability=1), GripState) is not None  # an int is a number
    for bad in (enc(probability=True), enc(seq="1"), enc(source_ts_ns=10**400), enc(seq=2**63)):
        assert bus.decode(KEYS.grip, bad, GripState) is None
    assert bus.dropped[KEYS.grip] == 4
