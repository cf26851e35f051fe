"""ingest and kinematics as real processes over a real zenoh router."""

import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.bus import Bus
from schemas.messages import ArmIncrement, Command, CommandKind, ServiceStats
from sim.arm_ik import arm_orientations
from sim.paths import min_jerk
from teleop.stack import ServiceSpec, Stack

pytestmark = pytest.mark.integration


class Collector:
    """Messages of one type from the bus, thread-safe."""

    def __init__(self, bus: Bus, key: str, model):
        self._lock = threading.Lock()
        self._items = []
        bus.subscribe(key, model, lambda msg, _key: self._add(msg))

    def _add(self, msg) -> None:
        with self._lock:
            self._items.append(msg)

    @property
    def items(self) -> list:
        with self._lock:
            return list(self._items)


def run_ingest_and_kinematics(
    tmp_path, session: str, ingest_args: list[str], module: str | None = "sim"
):
    with Stack(session, log_dir=tmp_path / "logs") as stack:
        bus = Bus(stack.session, "test")
        increments = Collector(bus, stack.keys.arm_increment, ArmIncrement)
        commands = Collector(bus, stack.keys.command, Command)
        stats = Collector(bus, stack.keys.stats("kinematics"), ServiceStats)
        stack.start(ServiceSpec("kinematics"))
        stack.wait_alive(["kinematics"])
        stack.start(ServiceSpec("ingest", ingest_args, module=module, restart=False))
        assert stack.wait_exit("ingest", timeout_s=90) == 0
        time.sleep(1.2)  # the last increments, and a stats message after them
    return increments.items, commands.items, stats.items


def test_increments_add_up_to_a_10cm_wrist_displacement(tmp_path):
    """Virtual operator (ideal profile) moving 10 cm along +y: Σ Δp after engaging is 10 cm."""
    path = tmp_path / "line.csv"
    t = np.arange(0.0, 3.51, 0.01)
    y = 0.10 * min_jerk((t - 0.5) / 2.0)
    path.write_text("t_s,x_m,y_m,z_m\n" + "".join(f"{a:.2f},0,{b:.7f},0\n" for a, b in zip(t, y)))
    incs, cmds, stats = run_ingest_and_kinematics(
        tmp_path,
        "it_ingest_line",
        ["--profile", "ideal", "--path", str(path), "--duration", "10.5"],
    )
    engaged = [c.source_ts_ns for c in cmds if c.kind is CommandKind.ENGAGE]
    assert len(engaged) == 3
    after = [i for i in incs if i.source_ts_ns > engaged[0]]
    total = np.sum([i.delta_p_m for i in after], axis=0)
    assert np.linalg.norm(total - [0.0, 0.10, 0.0]) < 1e-3, total
    # One increment per forearm sample after the 1 s calibration, each chained to the previous one.
    assert abs(len(incs) - 50 * (10.5 - 1.0)) < 10
    assert incs[0].prev_seq == -1 and all(b.prev_seq == a.seq for a, b in zip(incs, incs[1:]))
    assert stats and stats[-1].counters.get("calibrations") == 1


def test_kinematics_publishes_increments_from_replayed_quaternions(tmp_path):
    """No virtual operator: recorded band quaternions (with unknown yaw offsets) from a CSV file."""
    arm = ArmModel()
    t = np.arange(0.0, 3.0, 0.02)
    target = np.array([0.45, 0.05, -0.05])
    s = min_jerk((t - 1.2) / 1.5)[:, None]
    wrist = arm.reference_wrist_position + s * (target - arm.reference_wrist_position)
    q_u, q_f = arm_orientations(arm, wrist)
    offset_u, offset_f = (
        Rotation.from_euler("z", 20, degrees=True),
        Rotation.from_euler("z", -12, degrees=True),
    )
    meas_u = (offset_u * Rotation.from_quat(q_u, scalar_first=True)).as_quat(scalar_first=True)
    meas_f = (offset_f * Rotation.from_quat(q_f, scalar_first=True)).as_quat(scalar_first=True)
    csv = tmp_path / "bands.csv"
    rows = [",".join(f"{v:.9f}" for v in (ti, *qu, *qf)) for ti, qu, qf in zip(t, meas_u, meas_f)]
    csv.write_text("t_s,qu_w,qu_x,qu_y,qu_z,qf_w,qf_x,qf_y,qf_z\n" + "\n".join(rows) + "\n")
    incs, _, _ = run_ingest_and_kinematics(
        tmp_path, "it_ingest_csv", ["--source", "csv", "--imu", str(csv)], module=None
    )
    # every row after the 1 s calibration; the newest forearm sample may still wait for the
    # upper-arm sample that would bracket it
    # (its instant is estimated from arrival stamps) when the file ends
    assert len(t) - 51 <= len(incs) <= len(t) - 50
    np.testing.assert_allclose(incs[-1].wrist_position_m, target, atol=1e-6)
    total = np.sum([i.delta_p_m for i in incs], axis=0)
    np.testing.assert_allclose(total, target - arm.reference_wrist_position, atol=1e-6)
