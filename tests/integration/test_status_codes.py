"""A ServiceContext publishes its status code with the declared kinds of its counters."""

import logging

import zenoh

from common.counters import Counters
from common.service import ServiceContext
from schemas.keys import SessionKeys
from schemas.messages import CounterKind, ServiceStats
from schemas.status import EmgStatus
from teleop.status import StatusBoard
from tests.waiting import wait_for


def test_a_service_publishes_its_status_and_its_counters_kinds(router_endpoint, zsession, caplog):
    keys = SessionKeys("codes")
    received: list[ServiceStats] = []
    sub = zsession.declare_subscriber(
        keys.stats("emg"),
        lambda s: received.append(ServiceStats.model_validate_json(s.payload.to_bytes())),
    )
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{router_endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    counts = {"frames": 10, "dropped_rate": 2, "frames_lost": 1, "mystery": 3}
    with (
        caplog.at_level(logging.WARNING),
        ServiceContext("emg", conf, keys.session, install_signals=False) as ctx,
    ):
        ctx.add_counters(
            lambda: dict(counts),
            Counters(fault=["dropped_*"], link=["frames_lost"], count=["frames"]),
        )
        ctx.report_status(lambda: EmgStatus.STALE)
        wait_for(lambda: received, 10, "the service's stats")
    sub.undeclare()
    msg = received[-1]
    assert msg.status == "STALE"
    assert {k: msg.counters[k] for k in counts} == counts
    assert msg.counter_kinds == {"dropped_rate": CounterKind.FAULT, "frames_lost": CounterKind.LINK}
    assert "counter mystery is not declared" in caplog.text
    board = StatusBoard(keys.session)
    board.on_stats(msg, 0)
    assert board.report(0)["problems"] == ["emg: STALE", "emg: dropped_rate = 2"]
