"""`teleop service kinematics` alone, fed by `teleop replay` of recorded band quaternions."""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import ArmIncrement, ImuSample
from sim.arm_ik import arm_orientations

KEYS = SessionKeys("alone")
TELEOP = str(Path(sys.executable).with_name("teleop"))


def write_recording(path: Path) -> np.ndarray:
    """An MCAP file like `teleop record` writes: 4 s of both bands at 50 Hz,
    wrist moving 8 cm in y."""
    arm = ArmModel()
    t = np.arange(0.0, 4.0, 0.02)
    s = np.clip((t - 1.5) / 1.5, 0, 1)[:, None]
    wrist = arm.reference_wrist_position + s * np.array([-0.1, 0.08, -0.05])
    q_u, q_f = arm_orientations(arm, wrist)
    yaw = {
        "upper": Rotation.from_euler("z", 25, degrees=True),
        "forearm": Rotation.from_euler("z", -8, degrees=True),
    }
    t0 = time.time_ns()
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        channels = {band: w.register_channel(KEYS.imu(band), "json", 0) for band in yaw}
        for i, ti in enumerate(t):
            for band, q in (("upper", q_u[i]), ("forearm", q_f[i])):
                ts = t0 + int(ti * 1e9)
                meas = (yaw[band] * Rotation.from_quat(q, scalar_first=True)).as_quat(
                    scalar_first=True
                )
                msg = ImuSample(
                    session=KEYS.session,
                    seq=i,
                    source_ts_ns=ts,
                    publish_ts_ns=ts,
                    band=band,
                    quaternion=tuple(meas),
                )
                w.add_message(
                    channels[band],
                    log_time=ts,
                    data=msg.model_dump_json().encode(),
                    publish_time=ts,
                )
        w.finish()
    return wrist


def test_kinematics_alone_on_a_replayed_recording(router_endpoint, zsession, tmp_path):
    wrist = write_recording(tmp_path / "bands.mcap")
    incs = []
    Bus(zsession, "test").subscribe(KEYS.arm_increment, ArmIncrement, lambda m, k: incs.append(m))
    flags = ["-m", "client", "-e", router_endpoint, "--no-multicast-scouting"]
    kin = subprocess.Popen([TELEOP, "service", "kinematics", *flags, "--session", KEYS.session])
    try:
        deadline = time.monotonic() + 120
        while (
            not list(zsession.liveliness().get(KEYS.alive("kinematics")))
            and time.monotonic() < deadline
        ):
            time.sleep(0.2)
        replay = subprocess.run(
            [TELEOP, "replay", str(tmp_path / "bands.mcap"), *flags],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert replay.returncode == 0, replay.stderr
        time.sleep(0.5)
    finally:
        kin.terminate()
        assert kin.wait(timeout=15) == 0
    assert len(incs) > 100
    # Calibrated away the unknown yaw offsets: the last
    # increment's absolute wrist is the recorded one.
    np.testing.assert_allclose(incs[-1].wrist_position_m, wrist[-1], atol=1e-3)
    total = np.sum([i.delta_p_m for i in incs], axis=0)
    np.testing.assert_allclose(
        total, wrist[-1] - incs[0].wrist_position_m + incs[0].delta_p_m, atol=1e-6
    )
