"""Re-zero over the bus: `teleop rezero` drives the kinematics service and reports what was
removed."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from common.bus import Bus
from common.service import ServiceContext
from common.zenoh_args import client_config
from schemas.messages import ArmIncrement, Band, ImuSample
from services.kinematics.node import KinematicsNode
from services.kinematics.pipeline import KinematicsPipeline
from tests.unit.test_calibration_rezero import ARM, MOUNT, aligned, measured


def test_teleop_rezero_over_the_bus(router_endpoint):
    """The kinematics node (in this process) on a real router; `teleop rezero` as a user runs it."""
    from teleop.cli import app

    session = "rezero_it"
    with ServiceContext(
        "kinematics", client_config(router_endpoint), session, install_signals=False
    ) as ctx:
        KinematicsNode(ctx, KinematicsPipeline(ARM, alignment=aligned(10.0, -5.0)))
        ctx.ready()
        bus = Bus(ctx.session, "test")
        increments, lock = [], threading.Lock()
        bus.subscribe(
            ctx.keys.arm_increment,
            ArmIncrement,
            lambda m, _k: (lock.acquire(), increments.append(m), lock.release()),
        )
        pubs = {b: bus.publisher(ctx.keys.imu(b.value)) for b in Band}
        stop = threading.Event()

        def operator() -> None:  # holds the reference pose, headings drifted by +2.5° / -1.5°
            seq = 0
            while not stop.wait(0.02):
                ts = time.time_ns()
                for band, q in (
                    (Band.UPPER, measured(12.5, Rotation.identity())),
                    (Band.FOREARM, measured(-6.5, Rotation.identity(), MOUNT)),
                ):
                    pubs[band].put(
                        ImuSample(
                            session=session,
                            seq=seq,
                            source_ts_ns=ts,
                            band=band,
                            quaternion=tuple(q),
                        )
                    )
                seq += 1

        thread = threading.Thread(target=operator, daemon=True)
        thread.start()
        try:
            result = CliRunner().invoke(
                app,
                [
                    "rezero",
                    "-m",
                    "client",
                    "-e",
                    router_endpoint,
                    "--no-multicast-scouting",
                    "-s",
                    session,
                    "--countdown",
                    "0",
                    "--timeout",
                    "10",
                ],
            )
            time.sleep(0.3)
        finally:
            stop.set()
            thread.join()
    assert result.exit_code == 0, result.output
    answer = json.loads(result.stdout.strip().splitlines()[-1])
    assert answer["rezeroed"] and answer["heading_drift_removed_deg"] == pytest.approx(
        {"upper": 2.5, "forearm": -1.5}, abs=0.01
    )
    with lock:
        chain_starts = [inc for inc in increments if inc.prev_seq == -1]
        last = increments[-1]
    assert len(chain_starts) == 2  # the start, and the re-zero
    assert np.allclose(last.wrist_position_m, [0.55, 0.0, 0.0], atol=1e-6)
