"""How a grasp detector is scored on labelled recordings (the same for every configuration).

Two ways to label the samples a decision is judged against (:class:`Labels`):

- **aligned** (the goals): the muscle's own changes. For each prompt change, the aligned change is
  where the muscle level (8-channel mean |x|, trailing mean over ``ONSET_SMOOTH_S``) crosses the
  session's midpoint (halfway between its median rest and median squeeze levels) in the prompt's
  direction and then stays on the new side for ``SUSTAIN_SHARE`` of the next ``SUSTAIN_S``: of such
  crossings within ``ALIGN_SEARCH_S`` of the prompt change (and no further than halfway to the
  neighbouring changes), the nearest to it. A block whose start or
  end has no such crossing (the person did not squeeze, or did not relax, near the prompt) is not
  scored: ``unscorable_blocks``. Windows starting less than ``ALIGNED_SETTLE_S`` after a change
  are not scored. Where the envelope does not tell a squeeze from rest at all (the session's
  squeeze level below ``MIN_CONTRAST`` times its rest level: some people squeeze with muscles the
  band barely sees, or with less activity than their restless rest), there is no muscle change to
  find, and the session is scored by its prompts (``labelled_by`` "prompts"; counted in the report).
- **prompt** (``prompt_aligned`` in the report, the scoring before): the prompts as recorded;
  windows starting less than ``SETTLE_S`` (0.5 s) after a prompt change are not scored.

For either, a window is *scored* when all its samples carry one label, it is not too soon after a
change and lies in a scorable block; its decision is due at its last sample (causal).

- ``balanced_accuracy``: mean of the recall of rest and of fist over scored windows.
- ``false_close_rate``: share of scored rest windows decided closed.
- ``false_activations_per_min``: decisions that close the gripper (open to closed) due at rest,
  per minute of rest: all of ``0.txt`` ("hibernation", small hand movements) and the rest blocks
  of ``7.txt`` without ``ALIGNED_SETTLE_S`` (or ``SETTLE_S``) after and before their changes (a
  close that comes just before the muscle's crossing is the squeeze's, not a false one).
- ``onset_latency_ms``: for each rest-to-fist change, the muscle onset is the first sample from the
  change on where the level reaches the midpoint (for aligned labels: the crossing itself);
  latency = first closed decision at or after the onset, minus the onset; a change with no closed
  decision before the block ends counts as a missed onset. Per session the median and the p90.
- ``decision_switches`` vs ``label_switches``: how often the gripper toggles against how often
  the labels did (extra toggles are chatter).
- ``reaction_error_rate`` / ``steady_error_rate`` (diagnostics, not goals): share of wrong
  decisions among scored windows that start less than ``REACTION_S`` after a change and among the
  later ones.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from common.myo_readings import Segment, samples_since_change
from services.emg import (
    FIST,
    REST,
    SETTLE_S,
    UNSCORED,
    FeatureConfig,
    samples_until_change,
    window_ends,
    window_labels,
)

#: Bench protocols (see bench.py), and a diagnostic that is not a protocol: the within-session
#: test part scored by a model fitted on that very test part (what the labels allow).
PROTOCOLS = ("within-session", "cross-session", "recalibrated")
CEILING = "within-session-ceiling"
SCORINGS = ("aligned", "prompt")
ALIGNED_SETTLE_S = 0.25
ALIGN_SEARCH_S = 2.0
SUSTAIN_S = 0.1
SUSTAIN_SHARE = 1.0
#: Squeeze level / rest level below which the envelope cannot place the muscle's changes (chosen
#: on the development participants: their ratios are 0.9-1.4 (10000, 99998) or 1.9 and more).
MIN_CONTRAST = 1.5
ONSET_SMOOTH_S = 0.05
REACTION_S = 1.5
__all__ = [
    "ALIGNED_SETTLE_S",
    "CEILING",
    "FIST",
    "PROTOCOLS",
    "REST",
    "SCORINGS",
    "SETTLE_S",
    "UNSCORED",
    "Labels",
    "Onset",
    "SessionScore",
    "activation",
    "aligned_labels",
    "onsets",
    "prompt_labels",
    "score_session",
    "session_labels",
    "session_levels",
    "window_targets",
]


def activation(
    emg: np.ndarray, sample_rate_hz: float, smooth_s: float = ONSET_SMOOTH_S
) -> np.ndarray:
    """Mean |x| over channels, trailing mean over ``smooth_s`` (shorter at the very start)."""
    level = np.abs(emg.astype(np.float64)).mean(axis=1)
    n = max(1, int(round(smooth_s * sample_rate_hz)))
    csum = np.concatenate([[0.0], np.cumsum(level)])
    idx = np.arange(1, len(level) + 1)
    lo = np.maximum(idx - n, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


@dataclass(frozen=True)
class Labels:
    """What one segment's samples are scored against.

    ``grip`` (n,) bool: fist; ``usable`` (n,) bool: in a scorable block; ``block`` (n,) int: block
    index in the file; ``unscorable`` the indices of the blocks not scored; ``rises`` the sample
    indices of the rest-to-fist changes onsets are measured from, ``rise_ends`` where each of
    their blocks ends; ``settle`` [samples] not scored after a change.
    """

    grip: np.ndarray
    usable: np.ndarray
    block: np.ndarray
    unscorable: frozenset[int]
    rises: np.ndarray
    rise_ends: np.ndarray
    settle: int
    since_change: np.ndarray = field(
        default=None
    )  # computed from grip unless given (kept by part())
    labelled_by: str = "prompts"  # or "muscle"

    def __post_init__(self) -> None:
        if self.since_change is None:
            object.__setattr__(self, "since_change", samples_since_change(self.grip))
        object.__setattr__(self, "_until_change", samples_until_change(self.grip))

    def __len__(self) -> int:
        return len(self.grip)

    def part(self, start: int, stop: int | None = None) -> Labels:
        """The labels of samples [start, stop), as :meth:`Segment.split` cuts them."""
        stop = len(self) if stop is None else stop
        keep = (self.rises >= start) & (self.rises < stop)
        rows = slice(start, stop)
        return Labels(
            self.grip[rows],
            self.usable[rows],
            self.block[rows],
            self.unscorable,
            self.rises[keep] - start,
            np.minimum(self.rise_ends[keep], stop) - start,
            self.settle,
            self.since_change[rows],
            self.labelled_by,
        )

    @property
    def blocks(self) -> int:
        return len(np.unique(self.block))

    @property
    def unscorable_blocks(self) -> int:
        return len(set(np.unique(self.block).tolist()) & self.unscorable)

    def window_targets(self, config: FeatureConfig) -> np.ndarray:
        """Per window: FIST, REST or UNSCORED."""
        return window_labels(self.grip, self.since_change, config, self.settle, self.usable)

    def rest_time(self) -> np.ndarray:
        """Samples where a closing decision is a false activation (see the module docstring)."""
        return (
            self.usable
            & ~self.grip
            & (self.since_change >= self.settle)
            & (self._until_change > self.settle)
        )


def prompt_labels(segment: Segment, settle_s: float = SETTLE_S) -> Labels:
    """The segment's own labels (the prompts), every block scorable."""
    grip = segment.grip
    changes = np.flatnonzero(grip[1:] != grip[:-1]) + 1
    block = np.zeros(len(grip), np.int64)
    block[changes] = 1
    block = np.cumsum(block)
    rises = changes[grip[changes]]
    falls = changes[~grip[changes]]
    ends = np.array([next((f for f in falls if f > r), len(grip)) for r in rises], dtype=np.int64)
    return Labels(
        grip,
        np.ones(len(grip), bool),
        block,
        frozenset(),
        rises,
        ends,
        int(round(settle_s * segment.sample_rate_hz)),
        segment.since_change,
    )


def _crossing(
    level: np.ndarray, midpoint: float, rising: bool, change: int, lo: int, hi: int, sustain: int
) -> int | None:
    """The sample in [lo, hi) nearest to ``change`` where ``level`` crosses ``midpoint`` in the
    given direction and then stays on the new side for ``SUSTAIN_SHARE`` of the next ``sustain``
    samples (a flicker across the midpoint is no change); None if there is none."""
    side = level >= midpoint if rising else level < midpoint
    idx = np.arange(max(lo, 1), hi)
    starts = idx[side[idx] & ~side[idx - 1]]  # on the new side, the sample before on the old one
    csum = np.r_[0, np.cumsum(side.astype(np.int64))]
    ends = np.minimum(starts + sustain, len(level))
    starts = starts[csum[ends] - csum[starts] >= SUSTAIN_SHARE * (ends - starts)]
    return int(starts[np.argmin(np.abs(starts - change))]) if len(starts) else None


def aligned_labels(
    segment: Segment,
    level: np.ndarray,
    midpoint: float,
    settle_s: float = ALIGNED_SETTLE_S,
    search_s: float = ALIGN_SEARCH_S,
    sustain_s: float = SUSTAIN_S,
) -> Labels:
    """Labels that change where the muscle does (see the module docstring)."""
    grip, n, rate = segment.grip, len(segment), segment.sample_rate_hz
    changes = np.flatnonzero(grip[1:] != grip[:-1]) + 1
    search, sustain = int(round(search_s * rate)), max(1, int(round(sustain_s * rate)))
    bounds = np.r_[0, changes, n]
    aligned: list[int | None] = [0]
    for i, c in enumerate(changes, start=1):
        lo = max(c - search, (bounds[i - 1] + c + 1) // 2)
        hi = min(c + search + 1, (c + bounds[i + 1] + 1) // 2)
        aligned.append(_crossing(level, midpoint, bool(grip[c]), int(c), lo, hi, sustain))
    aligned.append(n)
    new_grip = np.zeros(n, bool)
    usable = np.zeros(n, bool)
    block = np.zeros(n, np.int64)
    unscorable = set()
    for i in range(len(bounds) - 1):
        start = aligned[i] if aligned[i] is not None else bounds[i]
        stop = aligned[i + 1] if aligned[i + 1] is not None else bounds[i + 1]
        new_grip[start:stop] = grip[bounds[i]]
        block[start:stop] = i
        ok = aligned[i] is not None and aligned[i + 1] is not None
        usable[start:stop] = ok
        if not ok:
            unscorable.add(i)
    rises = [
        (aligned[i], aligned[i + 1] if aligned[i + 1] is not None else bounds[i + 1])
        for i in range(1, len(bounds) - 1)
        if grip[bounds[i]] and aligned[i] is not None
    ]
    return Labels(
        new_grip,
        usable,
        block,
        frozenset(unscorable),
        np.array([r for r, _ in rises], dtype=np.int64),
        np.array([e for _, e in rises], dtype=np.int64),
        int(round(settle_s * rate)),
        labelled_by="muscle",
    )


def _levels(segments: list[Segment]) -> tuple[list[np.ndarray], float, float]:
    """Each segment's muscle level, and the session's median rest and median squeeze levels (by
    the prompts, over all ``segments``)."""
    levels = [activation(s.emg, s.sample_rate_hz) for s in segments]
    grip, level = np.concatenate([s.grip for s in segments]), np.concatenate(levels)
    rest_level = float(np.median(level[~grip])) if (~grip).any() else 0.0
    fist_level = float(np.median(level[grip])) if grip.any() else rest_level
    return levels, rest_level, fist_level


def session_levels(segments: list[Segment]) -> tuple[list[np.ndarray], float]:
    """Each segment's muscle level and the session's
    midpoint between its rest and squeeze levels."""
    levels, rest_level, fist_level = _levels(segments)
    return levels, 0.5 * (rest_level + fist_level)


def session_labels(segments: list[Segment], scoring: str) -> list[Labels]:
    """Labels of a whole session's segments (all its files, in full) by ``scoring``."""
    if scoring not in SCORINGS:
        raise ValueError(f"unknown scoring {scoring!r}: choose one of {', '.join(SCORINGS)}")
    levels, rest_level, fist_level = _levels(segments)
    if scoring == "prompt" or fist_level < MIN_CONTRAST * rest_level:
        return [prompt_labels(s) for s in segments]
    midpoint = 0.5 * (rest_level + fist_level)
    return [aligned_labels(s, lv, midpoint) for s, lv in zip(segments, levels)]


def window_targets(
    segment: Segment, config: FeatureConfig, labels: Labels | None = None
) -> np.ndarray:
    """Per window of ``segment``: FIST, REST or UNSCORED (by its prompts unless ``labels``)."""
    return (labels or prompt_labels(segment)).window_targets(config)


@dataclass(frozen=True)
class Onset:
    change: int  # sample index of the rest-to-fist change
    onset: int | None  # muscle onset sample, None if the level never reached the midpoint
    latency_ms: float | None  # None: no onset, or no closed decision before the block ends


def onsets(
    labels: Labels,
    level: np.ndarray,
    closed: np.ndarray,
    config: FeatureConfig,
    midpoint: float,
    sample_rate_hz: float,
) -> list[Onset]:
    """Onset latency of every rest-to-fist change of ``labels``
    (``closed``: per-window decisions)."""
    closed_at = window_ends(len(labels), config)[np.asarray(closed, dtype=bool)]
    out = []
    for change, block_end in zip(labels.rises, labels.rise_ends):
        above = np.flatnonzero(level[change:block_end] >= midpoint)
        if not len(above):
            out.append(Onset(int(change), None, None))
            continue
        onset = int(change + above[0])
        hits = closed_at[(closed_at >= onset) & (closed_at < block_end)]
        latency = (hits[0] - onset) * 1000.0 / sample_rate_hz if len(hits) else None
        out.append(Onset(int(change), onset, latency))
    return out


@dataclass(frozen=True)
class SessionScore:
    """Scores of one tested session under one scoring (one JSON entry of the bench)."""

    session: str
    labelled_by: str  # "muscle" (aligned changes) or "prompts"
    balanced_accuracy: float
    false_close_rate: float
    onset_latency_ms: float | None  # median over the detected onsets
    p90_onset_latency_ms: float | None
    false_activations: int  # closing decisions at rest
    rest_minutes: float  # the rest time they were counted over
    false_activations_per_min: float | None
    scored_windows: int
    blocks: int
    unscorable_blocks: int
    onsets: int  # rest-to-fist changes whose muscle onset was found
    missed_onsets: int  # of those, with no closed decision before the block ends
    decision_switches: int  # open/close changes of the decision (chatter shows here)
    label_switches: int  # label changes in the tested data (what an ideal detector would do)
    reaction_error_rate: float | None  # wrong / scored windows starting < REACTION_S after a change
    steady_error_rate: float | None  # wrong / the other scored windows (None: no such window)
    onset_latencies_ms: list[float] = field(default_factory=list)  # every detected onset's latency

    def to_dict(self) -> dict:
        return asdict(self)


def _share(flags: np.ndarray) -> float | None:
    return float(np.mean(flags)) if len(flags) else None


def score_session(
    name: str,
    segments: list[Segment],
    closed: list[np.ndarray],
    config: FeatureConfig,
    labels: list[Labels] | None = None,
    midpoint: float | None = None,
) -> SessionScore:
    """Score per-window decisions (``closed[i]`` for ``segments[i]``) of one session against
    ``labels`` (default: the segments' prompts); ``midpoint``: the session's muscle midpoint
    (default: from these segments)."""
    labels = labels or [prompt_labels(s) for s in segments]
    levels, own_midpoint = session_levels(segments)
    midpoint = own_midpoint if midpoint is None else midpoint
    targets = [lb.window_targets(config) for lb in labels]
    t = np.concatenate(targets)
    d = np.concatenate([np.asarray(c, dtype=bool) for c in closed])
    rest, fist = t == REST, t == FIST
    soon = np.concatenate(
        [  # window starts less than REACTION_S after a label change
            lb.since_change[np.arange(len(tg)) * config.hop] < round(REACTION_S * s.sample_rate_hz)
            for s, lb, tg in zip(segments, labels, targets)
        ]
    )
    scored, wrong = rest | fist, d != fist
    recalls = [np.mean(~d[rest])] if rest.any() else []
    recalls += [np.mean(d[fist])] if fist.any() else []
    found = [
        o
        for s, lb, lv, c in zip(segments, labels, levels, closed)
        for o in onsets(lb, lv, c, config, midpoint, s.sample_rate_hz)
        if o.onset is not None
    ]
    latencies = [o.latency_ms for o in found if o.latency_ms is not None]
    activations, rest_samples, rest_minutes = 0, 0, 0.0
    for s, lb, c in zip(segments, labels, closed):
        c = np.asarray(c, dtype=bool)
        closes = window_ends(len(s), config)[c & ~np.r_[False, c[:-1]]]
        at_rest = lb.rest_time()
        activations += int(at_rest[closes].sum())
        rest_samples += int(at_rest.sum())
        rest_minutes += float(at_rest.sum()) / s.sample_rate_hz / 60.0
    return SessionScore(
        session=name,
        labelled_by="muscle" if any(lb.labelled_by == "muscle" for lb in labels) else "prompts",
        balanced_accuracy=float(np.mean(recalls)) if recalls else float("nan"),
        false_close_rate=float(np.mean(d[rest])) if rest.any() else float("nan"),
        onset_latency_ms=float(np.median(latencies)) if latencies else None,
        p90_onset_latency_ms=float(np.percentile(latencies, 90)) if latencies else None,
        false_activations=activations,
        rest_minutes=round(rest_minutes, 4),
        false_activations_per_min=activations / rest_minutes if rest_samples else None,
        scored_windows=int(rest.sum() + fist.sum()),
        blocks=sum(lb.blocks for lb in labels),
        unscorable_blocks=sum(lb.unscorable_blocks for lb in labels),
        onsets=len(found),
        missed_onsets=sum(o.latency_ms is None for o in found),
        decision_switches=sum(
            int(np.count_nonzero(np.diff(np.asarray(c, dtype=np.int8)))) for c in closed
        ),
        label_switches=sum(int(np.count_nonzero(lb.grip[1:] != lb.grip[:-1])) for lb in labels),
        reaction_error_rate=_share(wrong[scored & soon]),
        steady_error_rate=_share(wrong[scored & ~soon]),
        onset_latencies_ms=latencies,
    )
