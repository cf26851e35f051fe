"""The typed bus over a real router: valid messages arrive, garbage is counted and dropped."""

import time

import zenoh

from common.bus import Bus
from common.zenoh_args import client_config
from schemas.messages import GripState
from tests.unit.test_common_bus import KEYS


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
