"""Recovery from faults with the services' nodes on a real router:

- a restarted kinematics or emg node keeps the run's calibration or model (ServiceContext state
  files); emg drops frames that are not newer than the newest (replayed, reordered, duplicated);
- the impairment of a running service can be changed (``control=1``), also per key.
"""

from __future__ import annotations

import time

import numpy as np
import zenoh

from common.arm_model import ArmModel
from common.impair import Impairment, control_key
from common.myo_readings import Segment
from common.service import STATE_DIR_ENV, ServiceContext
from common.zenoh_args import client_config
from schemas.messages import (
    Band,
    EmgFrame,
    ImuSample,
)
from services.emg.configs import detector_config
from services.emg.model import StreamSpec, train
from services.emg.node import EmgNode
from services.kinematics.node import CALIBRATION_STATE, KinematicsNode
from services.kinematics.pipeline import KinematicsPipeline
from sim.emg_synth import EmgSynth
from tests.unit.test_faults_recovery import BENT_ARM, _calibrated_pipeline


def test_a_restarted_kinematics_node_keeps_the_runs_calibration(
    router_endpoint, tmp_path, monkeypatch
):
    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path))
    first = _calibrated_pipeline()
    with ServiceContext(
        "kinematics", client_config(router_endpoint), "kin", install_signals=False
    ) as ctx:
        node = KinematicsNode(ctx, first)
        node._on_imu(Band.UPPER, _imu(Band.UPPER, 2 * 10**9, BENT_ARM[0]))  # saves once calibrated
        assert ctx.load_state(CALIBRATION_STATE) is not None
    with ServiceContext(
        "kinematics", client_config(router_endpoint), "kin", install_signals=False
    ) as ctx:
        second = KinematicsPipeline(ArmModel(), calibration_s=1.0)
        KinematicsNode(ctx, second)
        assert not second.calibration.collecting and second.counts["calibrations_restored"] == 1
        np.testing.assert_allclose(
            second.calibration.correct(*BENT_ARM), first.calibration.correct(*BENT_ARM)
        )


def _imu(band: Band, ts_ns: int, q) -> ImuSample:
    return ImuSample(
        session="kin", seq=0, source_ts_ns=ts_ns, band=band, quaternion=tuple(float(v) for v in q)
    )


# -- emg: model kept, stale frames dropped ---------------------------------------------------------
def _model():
    synth = EmgSynth(np.random.default_rng(0))
    intent = np.r_[np.zeros(500, bool), np.ones(400, bool)]
    return train(
        [Segment("synth", synth.generate(intent).astype(np.int16), intent)],
        detector_config("paper"),
        cross_validate=False,
    )


def _frame(seq: int, ts_ns: int) -> EmgFrame:
    return EmgFrame(session="emg", seq=seq, source_ts_ns=ts_ns, samples=[[1] * 8, [2] * 8])


def test_a_restarted_emg_node_keeps_its_model_and_drops_stale_frames(
    router_endpoint, tmp_path, monkeypatch
):
    monkeypatch.setenv(STATE_DIR_ENV, str(tmp_path))
    plan = [("rest", 2.5), ("fist", 2.0)]
    with ServiceContext("emg", client_config(router_endpoint), "emg", install_signals=False) as ctx:
        node = EmgNode(ctx, StreamSpec(), calibrate_plan=plan)
        node._switch(_model(), "test")  # as if the stream calibration had finished
    with ServiceContext("emg", client_config(router_endpoint), "emg", install_signals=False) as ctx:
        node = EmgNode(ctx, StreamSpec(), calibrate_plan=plan)
        assert node.stream.model is not None and node._calibrator is None  # no retraining mid-run
        now = time.time_ns()
        # a duplicate (seq 1 again) and a reordered frame (an older stamp) are stale; frames handed
        # over together share an arrival stamp and are ordered by their sequence numbers
        for seq, ts in (
            (0, now),
            (1, now + 10_000_000),
            (1, now + 10_000_000),
            (3, now - 10**9),
            (4, now + 20_000_000),
        ):
            node._on_frame(_frame(seq, ts), "k")
        counts = node.counters()
        assert counts["frames"] == 3 and counts["dropped_stale"] == 2


def test_a_service_started_with_control_follows_specs_on_its_control_key(
    router_endpoint, monkeypatch
):
    monkeypatch.setenv("TELEOP_IMPAIR", "control=1")
    with (
        ServiceContext(
            "kinematics", client_config(router_endpoint), "ctl", install_signals=False
        ) as ctx,
        zenoh.open(client_config(router_endpoint)) as bench,
    ):
        link = ctx.bus.impaired_link
        deadline = time.monotonic() + 10
        while link.current.loss != 0.5 and time.monotonic() < deadline:
            bench.put(control_key("ctl"), b"loss=0.5")
            time.sleep(0.1)
        assert link.current.loss == 0.5
        bench.put(control_key("ctl"), b"nonsense=1")  # ignored, with a warning
        bench.put(control_key("ctl"), b"")
        while link.current.loss != 0.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert link.current == Impairment(control=True)
