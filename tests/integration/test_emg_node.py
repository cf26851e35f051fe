"""``python -m services.emg`` as real processes over a real router, fed a real Myo recording.

One replay of ``10000-1/7.txt`` (from 2.34 s: 2.5 s rest, 5 s fist, 1.5 s rest) in 2-sample frames
at 200 Hz goes to two sessions: one service starts from a model file and is handed new models
while it runs (a good one, then bad ones); the other calibrates from the start of the stream.
"""

import base64
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from common.bus import Bus
from common.myo_readings import Segment, load_session
from common.rate import RateLoop
from schemas.keys import SessionKeys
from schemas.messages import EmgFrame, EmgModel, GripState, ServiceStats
from services.emg.configs import CONFIGS
from services.emg.features import FeatureConfig
from services.emg.model import dumps, save, train
from tests.emg_data import session_dir
from tests.waiting import wait_for

pytestmark = pytest.mark.integration

START, COUNT, FRAME = 468, 1800, 2  # samples of 7.txt replayed, samples per frame


def start_service(endpoint, session, args, log_path):
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.emg",
            "-m",
            "client",
            "-e",
            endpoint,
            "--no-multicast-scouting",
            "--session",
            session,
            *args,
        ],
        stdout=open(log_path, "w"),
        stderr=subprocess.STDOUT,
    )


def test_service_decides_switches_models_and_calibrates_from_the_stream(
    router_endpoint, zsession, tmp_path
):
    train_session = load_session(session_dir("10000-2"))
    replayed = load_session(session_dir("10000-1")).segments[1]
    emg = replayed.emg[START : START + COUNT]
    grip = replayed.grip[START : START + COUNT]
    first_model = tmp_path / "paper.skops"
    save(train(list(train_session.segments), CONFIGS["paper"]), first_model)
    hop20 = replace(CONFIGS["robust"], features=FeatureConfig(log=True, hop=20))
    second_model = dumps(train(list(train_session.segments), hop20))
    slow = [Segment(s.name, s.emg, s.grip, 100.0) for s in train_session.segments]
    wrong_rate_model = dumps(train(slow, CONFIGS["paper"]))

    switching, calibrating = SessionKeys("emg_switch"), SessionKeys("emg_calib")
    procs = [
        start_service(
            router_endpoint,
            switching.session,
            ["--model", str(first_model)],
            tmp_path / "switch.log",
        ),
        start_service(
            router_endpoint,
            calibrating.session,
            ["--calibrate-stream", "rest:2.5,fist:2.0", "--detector", "robust"],
            tmp_path / "calib.log",
        ),
    ]
    try:
        bus = Bus(zsession, "test")
        lock = threading.Lock()
        grips = {k.session: [] for k in (switching, calibrating)}
        stats = {k.session: [] for k in (switching, calibrating)}
        for keys in (switching, calibrating):
            bus.subscribe(keys.grip, GripState, lambda m, _k: grips[m.session].append(m))
            bus.subscribe(keys.stats("emg"), ServiceStats, lambda m, _k: stats[m.session].append(m))
        wait_for(lambda: all(stats.values()), 60, "both emg services to report")

        # Blocking publishers: this test is about the service, not about frames dropped under load.
        pubs = {k.session: bus.publisher(k.emg_raw, block=True) for k in (switching, calibrating)}
        model_pub = bus.publisher(switching.emg_model, block=True)
        frame_ts: list[int] = []  # source time of each frame's last sample
        loop = RateLoop(200.0 / FRAME)
        for i in range(COUNT // FRAME):
            now = time.time_ns()
            samples = emg[i * FRAME : (i + 1) * FRAME].tolist()
            for session, pub in pubs.items():
                pub.put(EmgFrame(session=session, seq=i, source_ts_ns=now, samples=samples))
            frame_ts.append(now)
            if i == 300:  # 3 s in: a good model with another hop
                model_pub.put(
                    EmgModel(
                        session=switching.session,
                        seq=0,
                        source_ts_ns=now,
                        skops_b64=base64.b64encode(second_model).decode(),
                    )
                )
            if i == 350:  # then a model for a 100 Hz stream and one that is not a model at all
                for j, payload in enumerate((wrong_rate_model, b"garbage")):
                    model_pub.put(
                        EmgModel(
                            session=switching.session,
                            seq=1 + j,
                            source_ts_ns=now,
                            skops_b64=base64.b64encode(payload).decode(),
                        )
                    )
            if i == 400:  # frames at an unexpected sample rate are dropped and counted
                for _ in range(3):
                    pubs[switching.session].put(
                        EmgFrame(
                            session=switching.session,
                            seq=i,
                            source_ts_ns=now,
                            samples=samples,
                            sample_rate_hz=100.0,
                        )
                    )
            loop.sleep()
        time.sleep(1.5)  # a last stats period

        with lock:
            switch_grips, calib_grips = (
                list(grips[switching.session]),
                list(grips[calibrating.session]),
            )
        index = {ts: i for i, ts in enumerate(frame_ts)}
        # Every decision is stamped with the newest sample's source time, one per hop.
        frames_of = [index[g.source_ts_ns] for g in switch_grips]
        steps = np.diff(frames_of)  # in frames; a frame dropped under load lengthens one step
        assert np.median(steps[:40]) == 10 // FRAME  # hop 10 with the first model
        assert np.median(steps[-40:]) == 20 // FRAME  # hop 20 after the switch, without a restart
        # Decisions follow the person: open at rest, closed while squeezing (label, 1 s settled).
        sample_of = np.array(frames_of) * FRAME + FRAME - 1
        closed = np.array([g.closed for g in switch_grips])
        settled_fist = grip[sample_of] & grip[np.maximum(sample_of - 200, 0)]
        settled_rest = ~grip[sample_of] & ~grip[np.maximum(sample_of - 200, 0)]
        assert closed[settled_fist].mean() > 0.95 and closed[settled_rest].mean() < 0.05

        # The calibrating service publishes nothing before 4.5 s of stream, then follows the fist.
        calib_samples = np.array([index[g.source_ts_ns] for g in calib_grips]) * FRAME + FRAME - 1
        assert calib_samples.min() >= 900
        calib_closed = np.array([g.closed for g in calib_grips])
        assert calib_closed[grip[calib_samples]].mean() > 0.9 and not calib_closed[-1]

        counters = stats[switching.session][-1].counters
        assert counters["models_accepted"] == 2 and counters["models_rejected"] == 2
        assert counters["dropped_rate"] == 3
        assert counters["frames"] + counters["frames_lost"] == COUNT // FRAME
        # each report covers its second's decisions (the last may have none: the stream had ended)
        assert any(
            s.timings_us.get("decide", {}).get("p50", 0) > 0 for s in stats[switching.session]
        )
        assert stats[calibrating.session][-1].counters["models_accepted"] == 1
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        codes = [p.wait(timeout=10) for p in procs]
    assert codes == [0, 0]
    log = (tmp_path / "switch.log").read_text()
    assert (
        "switched to model from bus" in log
        and "trained at 100 Hz" in log
        and "cannot read model" in log
    )


def test_every_thread_of_the_service_runs_at_the_paths_priority_after_loading_a_model(tmp_path):
    # zenoh starts a thread per subscriber callback, which keeps the policy of the thread that
    # declares the subscriber: declared under normal_priority (start-up's model loading), each
    # frame's decision ran at normal priority and, under load, waited seconds
    rng = np.random.default_rng(0)
    emg = np.concatenate([rng.normal(0, 2, (400, 8)), rng.normal(0, 40, (400, 8))])
    model = tmp_path / "synthetic.skops"
    save(
        train(
            [Segment("synthetic", emg, np.r_[np.zeros(400, bool), np.ones(400, bool)], 200.0)],
            CONFIGS["paper"],
        ),
        model,
    )
    log_path = tmp_path / "emg.log"
    env = {
        **os.environ,
        "OPENBLAS_NUM_THREADS": "1",  # no BLAS pool: every other thread is the service's or zenoh's
        "TELEOP_STATE_DIR": str(tmp_path / "state"),
    }
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.emg",
            "-m",
            "peer",
            "--no-multicast-scouting",
            "--session",
            "emg_threads",
            "--model",
            str(model),
        ],
        stdout=open(log_path, "w"),
        stderr=subprocess.STDOUT,
        env=env,
    )
    try:
        wait_for(
            lambda: "switched to model from file" in log_path.read_text(),
            60,
            "the service to load its model",
        )
        time.sleep(0.5)  # the subscriptions follow the switch
        policies = {
            int(t): os.sched_getscheduler(int(t)) for t in os.listdir(f"/proc/{proc.pid}/task")
        }
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
    assert len(policies) > 4  # main, zenoh's runtime, the callback and stats threads
    assert set(policies.values()) == {policies[proc.pid]}, policies  # all at the main thread's
    if os.nice(0) == 0 and os.geteuid() == 0:  # where SCHED_FIFO is permitted, that is it
        assert policies[proc.pid] == os.SCHED_FIFO
