"""The operator's forearm sEMG cut from real Myo recordings (``../shared/data/emg/myo-readings``).

A squeeze plays the settled fist stretches of a development participant's ``7.txt`` files, a
relaxed hand their settled rest stretches (and ``0.txt``, rest with slight hand movements), one
after the other and looping, so that every trial hears real muscle activity: the real squeeze
amplitudes (4-15 counts of mean absolute value against about 1 at rest) rather than a synthetic
burst. A change of intent switches stream at the next sample: the onset the emg detector sees
is a real one in its envelope (each fist stretch starts where the person had already squeezed),
and the operator's reaction time (``sim.human.OperatorParams``) comes before it.

The files are read with the dataset's loader (``common.myo_readings``), as the emg tools read them.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from common.myo_readings import SAMPLE_RATE_HZ, find_sessions, load_session, session_key

#: The participant whose recordings the operator squeezes with: one of the *development*
#: participants of the grasp split (teleop/emg/splits.py; a test holds the two together), so
#: results with it are development results. A typical squeezer (settled mean absolute value
#: 12-13.5 counts fist, 2.1-3.0 rest over its three sessions); 10000, the first in the folder,
#: barely squeezes (6-8 against 4.5-5.4).
DEVELOPMENT_PARTICIPANT = "78945"
#: Samples skipped after each label change (the person was still reacting to the prompt) [s].
SETTLE_S = 0.5


def myo_root() -> Path:
    """``shared/data/emg/myo-readings`` beside the repository, ``$TELEOP_MYO_READINGS``, or
    /work/shared."""
    candidates = (
        [Path(os.environ["TELEOP_MYO_READINGS"])] if "TELEOP_MYO_READINGS" in os.environ else []
    )
    repo = Path(__file__).resolve().parents[1]
    candidates += [
        repo / ".." / "shared" / "data" / "emg" / "myo-readings",
        Path("/work/shared/data/emg/myo-readings"),
    ]
    for root in candidates:
        if (root / "right_hand").is_dir():
            return root.resolve()
    raise FileNotFoundError(
        "the Myo recordings were not found: expected ../shared/data/emg/myo-readings "
        "beside the repository (or set TELEOP_MYO_READINGS)"
    )


@lru_cache(maxsize=4)
def participant_segments(
    participant: str = DEVELOPMENT_PARTICIPANT,
) -> tuple[np.ndarray, np.ndarray]:
    """(rest, fist): every settled rest and fist sample of the participant's sessions, (n, 8)
    int8."""
    rest, fist = [], []
    settle = int(SETTLE_S * SAMPLE_RATE_HZ)
    for folder in find_sessions(myo_root() / "right_hand"):
        if session_key(folder.name)[0] != participant:
            continue
        session = load_session(folder)
        for segment in session.segments:
            if segment.name.endswith("0.txt"):  # rest with slight hand movements, all of it
                rest.append(segment.emg)
                continue
            settled = segment.since_change >= settle
            rest.append(segment.emg[settled & ~segment.grip])
            fist.append(segment.emg[settled & segment.grip])
    if not fist:
        raise FileNotFoundError(f"no sessions of participant {participant} in {myo_root()}")
    return (np.concatenate(rest).astype(np.int8), np.concatenate(fist).astype(np.int8))


class RecordedEmg:
    """``generate(intent)`` -> (n, 8) int8 counts: the recordings' fist samples while the intent
    is to squeeze, rest samples otherwise (``EmgSynth``'s interface, for the virtual operator).

    Each trial starts at its own place in both streams (``rng``), so trials hear different squeezes.
    """

    def __init__(self, rng: np.random.Generator, participant: str = DEVELOPMENT_PARTICIPANT):
        self.rest, self.fist = participant_segments(participant)
        self._cursor = {
            False: int(rng.integers(len(self.rest))),
            True: int(rng.integers(len(self.fist))),
        }

    def generate(self, intent: np.ndarray) -> np.ndarray:
        intent = np.asarray(intent, dtype=bool)
        out = np.empty((len(intent), 8), dtype=np.int8)
        for squeeze, source in ((False, self.rest), (True, self.fist)):
            rows = np.flatnonzero(intent == squeeze)
            idx = (self._cursor[squeeze] + np.arange(len(rows))) % len(source)
            out[rows] = source[idx]
            self._cursor[squeeze] = int((self._cursor[squeeze] + len(rows)) % len(source))
        return out
