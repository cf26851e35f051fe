"""Which participants of ``myo-readings`` every choice about the detector is made on.

The development participants (every other one of the 19 in ``right_hand/``, sorted by name,
starting with the first; declared before any figure was computed on the split) are the only data
any choice is made on: features, model, regularisation, thresholds, dwell times, adaptation. Every
other participant found under a bench's ROOT is an evaluation participant; the goals are judged on
those.
"""

from __future__ import annotations

from common.myo_readings import session_key

DEVELOPMENT_PARTICIPANTS = frozenset(
    {"10000", "12548", "22222", "40052", "45678", "51425", "64917", "75489", "78945", "99998"}
)
SPLITS = ("development", "evaluation")


def split_of(participant: str) -> str:
    return "development" if participant in DEVELOPMENT_PARTICIPANTS else "evaluation"


def split_of_session(name: str) -> str:
    """The split of a ``<participant>-<session>`` folder name."""
    return split_of(session_key(name)[0])
