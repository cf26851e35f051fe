"""``--wait-for``: the operator's script starts only once the named services are alive."""

import subprocess
import sys
import time

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import ImuSample

KEYS = SessionKeys("waitfor")


def test_ingest_waits_for_liveliness_of_named_services(router_endpoint, zsession):
    got = []
    Bus(zsession, "test").subscribe(KEYS.imu_forearm, ImuSample, lambda m, k: got.append(m))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim",
            "-m",
            "client",
            "-e",
            router_endpoint,
            "--no-multicast-scouting",
            "--session",
            KEYS.session,
            "--profile",
            "ideal",
            "--duration",
            "3",
            "--wait-for",
            "robot",
        ]
    )
    try:
        time.sleep(6.0)  # start-up plus several polls: nothing may be published yet
        assert got == [] and proc.poll() is None
        token = zsession.liveliness().declare_token(KEYS.alive("robot"))
        assert proc.wait(timeout=30) == 0
        token.undeclare()
        assert len(got) > 50  # ~3 s at 50 Hz
    finally:
        if proc.poll() is None:
            proc.kill()
