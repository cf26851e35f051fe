"""The operator's forearm sEMG cut from real Myo recordings (``../shared/data/emg/myo-readings``).

A squeeze plays the settled fist stretches of a development participant's ``7.txt`` files, a
relaxed hand their settled rest stretches (and ``0.txt``, rest with slight hand movements), one
after the other and looping, so that every trial hears real muscle activity: the real squeeze
amplitudes (4-15 counts of mean absolute value against about 1 at rest) rather than a synthetic
burst. A change of intent switches stream at the next sample: the onset the emg detector sees
is a real one in its envelope (each fist stretch starts where the person had already squeezed),
and the operator's reaction time (``sim.human.OperatorParams``) comes before it.

sim imports only ``common`` and ``schemas``, so the files are read here with a small reader of
the dataset's line format (``e1..e8,label``; lines that do not parse are skipped), not with the
emg service's loader (services/emg/dataset.py, common/myo_readings.py on the emg branch).
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np

#: The participant whose recordings the operator squeezes with. It must be one of the
#: *development* participants of the split the emg branch declares in teleop/emg/splits.py (the
#: lead reconciles it at merge): results with it are development results. A typical squeezer
#: (settled mean absolute value 10-16 counts fist, 1.4-2.4 rest); 10000, the first in the folder,
#: barely squeezes (6-8 against 4.5-5.4).
DEVELOPMENT_PARTICIPANT = "19999"
REST_LABEL, FIST_LABEL = 0, 7
SAMPLE_RATE_HZ = 200.0
#: Samples skipped after each label change (the person was still reacting to the prompt) [s].
SETTLE_S = 0.5


def myo_root() -> Path:
    """``shared/data/emg/myo-readings`` beside the repository, ``$TELEOP_MYO_READINGS``,
    or /work/shared."""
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


def read_readings(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(n, 8) counts and (n,) labels of one file; lines that are not 9 integers are skipped."""
    try:  # the common case, fast; a file with a malformed line takes the careful path
        data = np.loadtxt(path, delimiter=",", dtype=np.int16, ndmin=2)
        if data.shape[1] == 9:
            return data[:, :8], data[:, 8]
    except ValueError:
        pass
    rows = []
    for line in path.read_text().splitlines():
        fields = line.strip().split(",")
        if len(fields) != 9:
            continue
        try:
            rows.append([int(f) for f in fields])
        except ValueError:
            continue
    data = np.array(rows, dtype=np.int16).reshape(-1, 9)
    return data[:, :8], data[:, 8]


def _settled(labels: np.ndarray, label: int) -> np.ndarray:
    """Mask of samples carrying ``label`` at least SETTLE_S after the label last changed."""
    settle = int(SETTLE_S * SAMPLE_RATE_HZ)
    mask = labels == label
    changes = np.flatnonzero(np.diff(labels) != 0) + 1
    for c in changes:
        mask[c : c + settle] = False
    return mask


@lru_cache(maxsize=4)
def participant_segments(
    participant: str = DEVELOPMENT_PARTICIPANT,
) -> tuple[np.ndarray, np.ndarray]:
    """(rest, fist): every settled rest and fist sample of the participant's sessions,
    (n, 8) int8."""
    rest, fist = [], []
    for session in sorted((myo_root() / "right_hand").glob(f"{participant}-*")):
        counts, labels = read_readings(session / "7.txt")
        rest.append(counts[_settled(labels, REST_LABEL)])
        fist.append(counts[_settled(labels, FIST_LABEL)])
        if (session / "0.txt").is_file():
            rest.append(read_readings(session / "0.txt")[0])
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
