"""`teleop lsl-outlet` over a real router: the bus streams offered to LSL, read by our inlet."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.bus import Bus
from common.service import ServiceContext
from common.zenoh_args import client_config
from schemas.keys import SessionKeys
from schemas.messages import Band, EmgFrame, ImuSample
from services.ingest.devices.lsl import LslInlet
from teleop.lsl_outlet import LslOutletNode
from tests.unit.test_devices_lsl import read_until, unique_prefix


def test_outlet_command_offers_the_bus_streams_to_lsl(router_endpoint):
    """Bus -> teleop lsl-outlet -> LSL -> our inlet device:
    values and timestamps survive the trip."""
    prefix, session = unique_prefix(), "lsl_outlet_test"
    keys = SessionKeys(session)
    with ServiceContext(
        "lsl-outlet", client_config(router_endpoint), session, install_signals=False
    ) as ctx:
        node = LslOutletNode(ctx, prefix)
        inlet = LslInlet(prefix, resolve_timeout_s=3.0, require_emg=True)
        inlet.connect()
        try:
            info = inlet._inlets["forearm"].info(timeout=2.0)
            labels = []
            channel = info.desc().child("channels").child("channel")
            while not channel.empty():
                labels.append(channel.child_value("label"))
                channel = channel.next_sibling()
            assert (
                labels == ["qw", "qx", "qy", "qz"] and info.desc().child_value("band") == "forearm"
            )
            bus = Bus(ctx.session, "test")
            pubs = {b: bus.publisher(keys.imu(b.value)) for b in Band}
            emg_pub = bus.publisher(keys.emg_raw)
            time.sleep(0.5)  # let the outlet's subscriptions reach the router
            now = time.time_ns()
            q = Rotation.from_euler("z", 40, degrees=True).as_quat(scalar_first=True)
            for k in range(5):
                for b in Band:
                    pubs[b].put(
                        ImuSample(
                            session=session,
                            seq=k,
                            source_ts_ns=now + k * 20_000_000,
                            band=b,
                            quaternion=tuple(q),
                        )
                    )
                emg_pub.put(
                    EmgFrame(
                        session=session,
                        seq=k,
                        source_ts_ns=now + k * 10_000_000,
                        samples=[[k] * 8, [-k] * 8],
                    )
                )
            imu, emg = read_until(
                inlet, lambda i, e: len(i) >= 10 and sum(len(c.samples) for c in e) >= 10
            )
        finally:
            inlet.disconnect()
        assert node.counters()["pushed_upper"] == 5 and node.counters()["pushed_emg"] == 10
    ups = [s for s in imu if s.band is Band.UPPER]
    assert [s.source_ts_ns for s in ups] == pytest.approx(
        [now + k * 20_000_000 for k in range(5)], abs=200_000
    )
    np.testing.assert_allclose(ups[0].quaternion, q, atol=1e-6)
    counts = np.concatenate([c.samples for c in emg])
    np.testing.assert_array_equal(counts[:, 0], [v for k in range(5) for v in (k, -k)])
    assert emg[-1].source_ts_ns == pytest.approx(now + 40_000_000, abs=200_000)
