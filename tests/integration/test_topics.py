"""The latency probe's and the bus's registered subscriptions against the registry, on a real
session."""

from __future__ import annotations

import pytest

from common.bus import Bus
from schemas import topics
from tests.unit.test_topics import S


def test_the_latency_probe_subscribes_what_the_registry_lists_for_it(zsession):
    from teleop.bench.latency_probe import LatencyProbe

    bus = Bus(zsession, "test")
    LatencyProbe(bus, S)  # subscribe_registered raises if its handlers and the registry disagree
    assert len(bus._subscribers) == len(topics.subscriptions("bench"))


def test_subscribe_registered_refuses_handlers_the_registry_does_not_list(zsession):
    bus = Bus(zsession, "test")
    with pytest.raises(ValueError, match="schemas/topics.py lists"):
        bus.subscribe_registered(S, "viewer", {"emg/raw": lambda msg, key: None})
