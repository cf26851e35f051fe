"""The ingest process publishing recorded EMG (myo-readings layout) over a real router."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from common.bus import Bus
from schemas.messages import EmgFrame
from teleop.stack import ServiceSpec, Stack


@pytest.mark.integration
def test_ingest_process_publishes_recorded_emg(tmp_path):
    rows = "".join(",".join(str((i + c) % 100 - 50) for c in range(8)) + ",0\n" for i in range(120))
    (tmp_path / "0.txt").write_text(rows)
    frames, lock = [], threading.Lock()
    with Stack("emg_csv_it", log_dir=tmp_path / "logs") as stack:
        Bus(stack.session, "test").subscribe(
            stack.keys.emg_raw,
            EmgFrame,
            lambda m, _k: (lock.acquire(), frames.append(m), lock.release()),
        )
        stack.start(
            ServiceSpec(
                "ingest",
                [
                    "--source",
                    "csv",
                    "--emg-csv",
                    str(tmp_path / "0.txt"),
                    "--wait-for",
                    "test-listener",
                ],
                restart=False,
            )
        )
        token = stack.session.liveliness().declare_token(stack.keys.alive("test-listener"))
        assert stack.wait_exit("ingest", timeout_s=60) == 0
        token.undeclare()
    with lock:
        samples = np.concatenate([f.samples for f in frames])
    assert len(frames) == 60 and [f.seq for f in frames] == list(range(60))
    np.testing.assert_array_equal(samples[:, 0], [(i % 100) - 50 for i in range(120)])
