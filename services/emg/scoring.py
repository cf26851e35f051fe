"""How a grasp detector is scored on labelled recordings (the same for every configuration).

- A window is *scored* when all its samples carry one label and it starts at least
  ``SETTLE_S`` after a label change (labels switch on a prompt; the person reacts later).
  Its decision is due at its last sample (causal).
- ``balanced_accuracy``: mean of the recall of rest and of fist over scored windows.
- ``false_close_rate``: share of scored rest windows decided closed.
- ``onset_latency_ms``: for each labelled rest-to-fist change, the muscle onset is the first
  sample from the change on where the 8-channel mean absolute value, smoothed over
  ``ONSET_SMOOTH_S`` (trailing mean), reaches halfway between the session's median rest and
  median fist levels; latency = first closed decision at or after the onset, minus the onset.
  A change with no closed decision before the next release counts as a missed onset.
- ``decision_switches`` vs ``label_switches``: how often the gripper toggles against how often
  the prompt did (extra toggles are chatter).
- ``reaction_error_rate`` / ``steady_error_rate`` (diagnostics, not goals): share of wrong
  decisions among scored windows that start less than ``REACTION_S`` after a label change
  (where a slow reaction to the prompt shows) and among the later ones.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from services.emg.dataset import Segment
from services.emg.features import FeatureConfig, window_count, window_ends

#: Bench protocols (see bench.py), and a diagnostic that is not a protocol: the within-session
#: test part scored by a model fitted on that very test part (what the labels allow).
PROTOCOLS = ("within-session", "cross-session")
CEILING = "within-session-ceiling"
SETTLE_S = 0.5
ONSET_SMOOTH_S = 0.05
REACTION_S = 1.5
UNSCORED, REST, FIST = -1, 0, 1


def window_targets(segment: Segment, config: FeatureConfig, settle_s: float = SETTLE_S) -> np.ndarray:
    """Per window: FIST, REST or UNSCORED (mixed labels or too soon after a change)."""
    n_windows = window_count(len(segment), config)
    starts = np.arange(n_windows) * config.hop
    ends = starts + config.window - 1
    settle = int(round(settle_s * segment.sample_rate_hz))
    # One label throughout <=> no change inside (start, end] <=> since_change[end] >= end - start.
    one_label = segment.since_change[ends] >= config.window - 1
    settled = segment.since_change[starts] >= settle
    targets = np.where(segment.grip[ends], FIST, REST).astype(np.int8)
    targets[~(one_label & settled)] = UNSCORED
    return targets


def activation(emg: np.ndarray, sample_rate_hz: float, smooth_s: float = ONSET_SMOOTH_S) -> np.ndarray:
    """Mean |x| over channels, trailing mean over ``smooth_s`` (shorter at the very start)."""
    level = np.abs(emg.astype(np.float64)).mean(axis=1)
    n = max(1, int(round(smooth_s * sample_rate_hz)))
    csum = np.concatenate([[0.0], np.cumsum(level)])
    idx = np.arange(1, len(level) + 1)
    lo = np.maximum(idx - n, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


@dataclass(frozen=True)
class Onset:
    change: int  # sample index of the rest-to-fist label change
    onset: int | None  # muscle onset sample, None if the level never reached the midpoint
    latency_ms: float | None  # None: no onset, or no closed decision before the release


def onsets(
    segment: Segment, level: np.ndarray, closed: np.ndarray, config: FeatureConfig, midpoint: float
) -> list[Onset]:
    """Onset latency of every rest-to-fist change in ``segment``.

    ``level`` is the segment's :func:`activation`, ``closed`` its per-window decisions and
    ``midpoint`` the activation level that marks the muscle onset.
    """
    grip = segment.grip
    rises = np.flatnonzero(~grip[:-1] & grip[1:]) + 1
    falls = np.flatnonzero(grip[:-1] & ~grip[1:]) + 1
    closed_at = window_ends(len(segment), config)[np.asarray(closed, dtype=bool)]
    out = []
    for change in rises:
        later_falls = falls[falls > change]
        block_end = int(later_falls[0]) if len(later_falls) else len(segment)
        above = np.flatnonzero(level[change:block_end] >= midpoint)
        if not len(above):
            out.append(Onset(int(change), None, None))
            continue
        onset = int(change + above[0])
        hits = closed_at[(closed_at >= onset) & (closed_at < block_end)]
        latency = (hits[0] - onset) * 1000.0 / segment.sample_rate_hz if len(hits) else None
        out.append(Onset(int(change), onset, latency))
    return out


@dataclass(frozen=True)
class SessionScore:
    """Scores of one tested session (one JSON entry of the bench)."""

    session: str
    balanced_accuracy: float
    false_close_rate: float
    onset_latency_ms: float | None  # median over the detected onsets
    scored_windows: int
    onsets: int  # rest-to-fist changes whose muscle onset was found
    missed_onsets: int  # of those, with no closed decision before the release
    decision_switches: int  # open/close changes of the decision (chatter shows here)
    label_switches: int  # label changes in the tested data (what an ideal detector would do)
    reaction_error_rate: float | None  # wrong / scored windows starting < REACTION_S after a change
    steady_error_rate: float | None  # wrong / the other scored windows (None: no such window)

    def to_dict(self) -> dict:
        return asdict(self)


def _share(flags: np.ndarray) -> float | None:
    return float(np.mean(flags)) if len(flags) else None


def score_session(
    name: str, segments: list[Segment], closed: list[np.ndarray], config: FeatureConfig
) -> SessionScore:
    """Score per-window decisions (``closed[i]`` for ``segments[i]``) of one session."""
    targets = [window_targets(s, config) for s in segments]
    t = np.concatenate(targets)
    d = np.concatenate([np.asarray(c, dtype=bool) for c in closed])
    rest, fist = t == REST, t == FIST
    soon = np.concatenate([  # window starts less than REACTION_S after a label change
        s.since_change[np.arange(len(tg)) * config.hop] < round(REACTION_S * s.sample_rate_hz)
        for s, tg in zip(segments, targets)
    ])
    scored, wrong = rest | fist, d != fist
    recalls = [np.mean(~d[rest])] if rest.any() else []
    recalls += [np.mean(d[fist])] if fist.any() else []
    levels = [activation(s.emg, s.sample_rate_hz) for s in segments]
    grip, level = np.concatenate([s.grip for s in segments]), np.concatenate(levels)
    rest_level = float(np.median(level[~grip])) if (~grip).any() else 0.0
    fist_level = float(np.median(level[grip])) if grip.any() else rest_level
    midpoint = 0.5 * (rest_level + fist_level)
    found = [
        o
        for s, lv, c in zip(segments, levels, closed)
        for o in onsets(s, lv, c, config, midpoint)
        if o.onset is not None
    ]
    latencies = [o.latency_ms for o in found if o.latency_ms is not None]
    return SessionScore(
        session=name,
        balanced_accuracy=float(np.mean(recalls)) if recalls else float("nan"),
        false_close_rate=float(np.mean(d[rest])) if rest.any() else float("nan"),
        onset_latency_ms=float(np.median(latencies)) if latencies else None,
        scored_windows=int(rest.sum() + fist.sum()),
        onsets=len(found),
        missed_onsets=sum(o.latency_ms is None for o in found),
        decision_switches=sum(int(np.count_nonzero(np.diff(np.asarray(c, dtype=np.int8)))) for c in closed),
        label_switches=sum(int(np.count_nonzero(s.grip[1:] != s.grip[:-1])) for s in segments),
        reaction_error_rate=_share(wrong[scored & soon]),
        steady_error_rate=_share(wrong[scored & ~soon]),
    )
