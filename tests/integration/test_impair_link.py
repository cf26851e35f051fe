"""The impairment hook in common/bus.py over a real router, and services taking it from the
environment."""

from __future__ import annotations

import time

import pytest
import zenoh

from common.bus import Bus
from common.impair import ENV_VAR, Impairment
from common.service import ServiceContext
from common.zenoh_args import client_config
from schemas.keys import SessionKeys
from schemas.messages import ImuSample
from tests.unit.test_impair_link import KEY

KEYS = SessionKeys("impair")


def test_no_impairment_means_the_plain_zenoh_put(zsession):
    pub = Bus(zsession, "plain").publisher(KEY)
    assert pub._send == pub._pub.put  # no wrapper, no thread: the default path costs nothing


def _imu(seq: int) -> ImuSample:
    return ImuSample(
        session="impair",
        seq=seq,
        source_ts_ns=time.time_ns(),
        band="upper",
        quaternion=(1.0, 0.0, 0.0, 0.0),
    )


def test_bus_impairs_matching_publishers_only(router_endpoint, zsession):
    other = zenoh.open(client_config(router_endpoint))
    try:
        rx = Bus(zsession, "rx")
        got = {KEYS.imu_upper: [], KEYS.stats("tx"): []}
        started = False
        probe_seq = 10_000  # never one of the test's seqs: a late probe is not counted
        rx.subscribe(
            KEYS.imu_upper,
            ImuSample,
            lambda m, k: got[k].append(m.seq) if m.seq != probe_seq or not started else None,
        )
        rx.subscribe(
            KEYS.stats("tx"),
            ImuSample,
            lambda m, k: got[k].append(m.seq) if m.seq != probe_seq or not started else None,
        )
        tx = Bus(other, "tx", impairment=Impairment.parse("loss=0.3,dup=0.1,seed=3"))
        # Subscriptions in place: probes from an unimpaired
        # bus on the same session arrive on both keys.
        probe = Bus(other, "probe")
        probes = [probe.publisher(KEYS.imu_upper), probe.publisher(KEYS.stats("tx"))]
        deadline = time.monotonic() + 10
        while not all(got.values()) and time.monotonic() < deadline:
            for p in probes:
                p.put(_imu(probe_seq))
            time.sleep(0.05)
        assert all(got.values()), "the subscriptions never saw a probe"
        started = True
        for seqs in got.values():
            seqs.clear()
        # block: zenoh itself must not drop (a full queue on a loaded host dropped 11 of 200): only
        # the impairment may
        imu, stats = (
            tx.publisher(KEYS.imu_upper, block=True),
            tx.publisher(KEYS.stats("tx"), block=True),
        )
        n = 200
        for seq in range(n):
            imu.put(_imu(seq))
            stats.put(_imu(seq))  # a key outside the filter, same payloads
            time.sleep(0.001)
        counters = tx.counters()
        expected = (
            n
            - counters[f"impair_lost:{KEYS.imu_upper}"]
            + counters[f"impair_duplicated:{KEYS.imu_upper}"]
        )
        deadline = time.monotonic() + 5
        while (
            len(got[KEYS.imu_upper]) < expected or len(got[KEYS.stats("tx")]) < n
        ) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert len(got[KEYS.stats("tx")]) == n
        assert len(got[KEYS.imu_upper]) == expected < n
        assert not any(k.startswith("impair_") and KEYS.stats("tx") in k for k in counters)
        tx.close()
    finally:
        other.close()


def test_services_take_the_impairment_from_the_environment(router_endpoint, monkeypatch):
    monkeypatch.setenv(ENV_VAR, "loss=0.05,delay=20")
    with ServiceContext(
        "imp", client_config(router_endpoint), "impair", install_signals=False
    ) as ctx:
        assert ctx.bus._impaired.spec == Impairment(loss=0.05, delay_ms=20)
    monkeypatch.setenv(ENV_VAR, "loss=2")
    with pytest.raises(ValueError, match="loss must be a probability"):
        # Rejected before connecting: this endpoint has no router, zenoh.open would fail otherwise.
        ServiceContext(
            "imp", client_config("tcp/127.0.0.1:9"), "impair", install_signals=False
        ).__enter__()
