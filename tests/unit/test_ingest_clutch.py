"""The double-squeeze clutch: what it takes for a gesture, what it refuses,
on real recordings too."""

from __future__ import annotations

import numpy as np
import pytest

from common.device import Device, EmgChunk, Reading
from schemas.messages import CommandKind
from services.ingest.clutch import ClutchParams, EmgClutch
from services.ingest.devices.gesture_clutch import GestureClutch
from teleop.bench.clutch import DEVELOPMENT_PARTICIPANTS, session_figures
from tests.emg_data import session_dir

RATE = 200


def signal(bursts_s: list[tuple[float, float]], total_s: float = 6.0, seed: int = 0) -> np.ndarray:
    """Rest noise (3 counts) with bursts of 30 counts at (start, length) [s]."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 3, (int(total_s * RATE), 8))
    for start, length in bursts_s:
        a, b = int(start * RATE), int((start + length) * RATE)
        x[a:b] = rng.normal(0, 30, (b - a, 8))
    return np.clip(np.round(x), -128, 127).astype(np.int8)


def detections(x: np.ndarray, params: ClutchParams = ClutchParams()) -> list[float]:
    clutch = EmgClutch(params)
    hits = []
    for i in range(0, len(x), 2):
        hits += clutch.update(x[i : i + 2], (i + 1) * clutch.dt_ns)
    return [t / 1e9 for t in hits]


def test_a_double_squeeze_is_detected_once_after_the_second_squeeze():
    hits = detections(signal([(3.0, 0.2), (3.4, 0.2)]))
    assert len(hits) == 1 and 3.6 < hits[0] < 4.1


@pytest.mark.parametrize(
    "bursts",
    [
        [(3.0, 0.2)],  # one squeeze
        [(3.0, 2.0)],  # a grasp
        [(3.0, 0.2), (3.4, 0.2), (3.8, 0.2)],  # three squeezes
        [(3.0, 0.2), (3.9, 0.2)],  # onsets 0.9 s apart
        [(3.0, 2.0), (5.2, 0.2), (5.5, 0.2)],  # squeezes straight after a grasp, no rest before
        [(3.0, 0.2), (3.4, 0.2), (3.7, 1.5)],  # a grasp right after: not the gesture
    ],
)
def test_other_activity_is_not_the_gesture(bursts):
    assert detections(signal(bursts, total_s=7.0)) == []


def test_the_device_wrapper_toggles_engage_and_disengage():
    x = signal([(3.0, 0.2), (3.4, 0.2), (6.0, 0.2), (6.4, 0.2)], total_s=8.0)

    class Emg(Device):
        name = "emg"

        def connect(self):
            self.i = 0

        def read(self):
            chunk = x[self.i : self.i + 2]
            self.i += 2
            return Reading(emg=[EmgChunk(self.i * 5_000_000, chunk)]) if len(chunk) else Reading()

        def disconnect(self):
            pass

    device = GestureClutch(Emg())
    device.connect()
    commands = [c for _ in range(len(x) // 2) for c in device.read().commands]
    assert [(c.kind, c.issuer) for c in commands] == [
        (CommandKind.ENGAGE, "emg-clutch"),
        (CommandKind.DISENGAGE, "emg-clutch"),
    ]
    assert device.counters()["clutch_gestures"] == 2


def test_no_false_engage_in_a_real_session_of_rest_and_grasps():
    """A development participant's session (rest 60 s, then 5 s rest / 5 s fist blocks)."""
    folder = session_dir(f"{sorted(DEVELOPMENT_PARTICIPANTS)[1]}-1")
    f = session_figures(ClutchParams(), folder)
    assert f.rest_min > 1.0 and f.fist_min > 0.2
    assert (f.false_rest, f.false_fist) == (0, 0)
    assert f.inserted > 5 and f.detected > 0  # some spliced double squeezes are found


def test_params_reject_nonsense():
    with pytest.raises(ValueError):
        ClutchParams(on_ratio=0.5)
    with pytest.raises(ValueError):
        ClutchParams(unknown=1)
