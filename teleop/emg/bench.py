"""Benchmark protocols over a folder of sessions, scored as in :mod:`teleop.emg.scoring`.

- ``within-session``: per session, calibrate on the first ``fraction`` (time order) of each of
  its files, test on the rest of them.
- ``cross-session``: per participant, train on the first session (lowest number), test on each
  of the participant's other sessions (all of each).
- ``recalibrated``: as cross-session, but the first wearing's model is adapted
  (:func:`services.emg.adapt`) to the start of the new wearing's ``7.txt`` up to the end of its
  second squeeze (rest, squeeze, rest, squeeze, as ``teleop emg calibrate`` prompts; at most
  ``RECALIBRATION_MAX_S``), and tested on the rest of that session (``0.txt``
  and ``7.txt`` after it).

``within-session-ceiling`` is a diagnostic, not a protocol: the same test parts as
``within-session``, scored by a model fitted on the test part itself. It is an optimistic bound
for the configuration: where it stays low, the labels (the person's reaction to the prompts),
not the calibration, limit the score.

Every tested session is scored twice, against the muscle (``aligned``, the goals) and against the
prompts (``prompt``). A session whose training data lacks a class (or a participant with a single
session, for cross-session) is reported in ``skipped`` with the reason, not scored.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.myo_readings import Segment, Session, session_key
from services.emg import (
    ADAPT_L2,
    DetectorConfig,
    GraspModel,
    ModelError,
    adapt,
    make_decision,
    run,
    train,
    window_features,
)
from teleop.emg.scoring import (
    CEILING,
    PROTOCOLS,
    SCORINGS,
    SessionScore,
    score_session,
    session_labels,
    session_levels,
)
from teleop.emg.splits import SPLITS, split_of_session

DEFAULT_CALIBRATION_FRACTION = 0.4
#: Recalibration: at most this much of the new wearing, and this many squeezes of it.
RECALIBRATION_MAX_S = 60.0
RECALIBRATION_SQUEEZES = 2

Progress = Callable[[str], None]
#: Per file of a session, the samples [start, stop) tested.
Parts = list[tuple[int, int]]


def decisions(
    model: GraspModel, probabilities: np.ndarray, decision: str | None = None
) -> np.ndarray:
    """Causal decisions of ``model``'s rule (or ``decision``), from reset,
    over time-ordered probabilities."""
    return run(make_decision(decision or model.decision, model.decision_period_s), probabilities)


def decide(model: GraspModel, segment: Segment, decision: str | None = None) -> np.ndarray:
    """Causal per-window decisions of ``model`` over one segment (decision rule from reset)."""
    return decisions(
        model, model.probabilities(window_features(segment.emg, model.features)), decision
    )


def _cut(segment: Segment, start: int, stop: int) -> Segment:
    return Segment(
        f"{segment.name}[{start}:{stop}]",
        segment.emg[start:stop],
        segment.grip[start:stop],
        segment.sample_rate_hz,
        segment.since_change[start:stop],
    )


def whole(session: Session) -> Parts:
    return [(0, len(s)) for s in session.segments]


def evaluate(
    model: GraspModel, session: Session, parts: Parts | None = None, decision: str | None = None
) -> dict[str, SessionScore]:
    """Score ``model`` on ``parts`` of ``session`` (default: all of it), by every scoring."""
    parts = parts or whole(session)
    segments = [_cut(s, a, b) for s, (a, b) in zip(session.segments, parts)]
    closed = [decide(model, s, decision) for s in segments]
    full = list(session.segments)
    midpoint = session_levels(full)[1]
    out = {}
    for scoring in SCORINGS:
        labels = [lb.part(a, b) for lb, (a, b) in zip(session_labels(full, scoring), parts)]
        out[scoring] = score_session(
            session.name, segments, closed, model.features, labels, midpoint
        )
    return out


def _median(values: list) -> float | None:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.median(values)) if values else None


def _percentile(values: list, q: float) -> float | None:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.percentile(values, q)) if values else None


def summarise(scores: list[SessionScore]) -> dict:
    """Top-level numbers of the bench over tested sessions (one scoring)."""
    return {
        "tested": len(scores),
        "median_balanced_accuracy": _median([s.balanced_accuracy for s in scores]),
        "p10_balanced_accuracy": _percentile([s.balanced_accuracy for s in scores], 10),
        "median_false_close_rate": _median([s.false_close_rate for s in scores]),
        "median_onset_latency_ms": _median([s.onset_latency_ms for s in scores]),
        # p90 over every onset of the sessions (pooled), the median over the sessions' medians.
        "p90_onset_latency_ms": _percentile([v for s in scores for v in s.onset_latencies_ms], 90),
        "false_activations_per_min": _median([s.false_activations_per_min for s in scores]),
        "false_activations_per_min_p90": _percentile(
            [s.false_activations_per_min for s in scores], 90
        ),
        "unscorable_blocks": sum(s.unscorable_blocks for s in scores),
        "labelled_by_prompts": sum(s.labelled_by == "prompts" for s in scores),
        "blocks": sum(s.blocks for s in scores),
        "missed_onsets": sum(s.missed_onsets for s in scores),
        "onsets": sum(s.onsets for s in scores),
        "decision_switches": sum(s.decision_switches for s in scores),
        "label_switches": sum(s.label_switches for s in scores),
    }


@dataclass
class BenchResult:
    """Per-session scores of one protocol and configuration (both scorings), and their summaries."""

    protocol: str
    config: str
    scores: dict[str, list[SessionScore]] = field(default_factory=lambda: {s: [] for s in SCORINGS})
    skipped: list[dict] = field(default_factory=list)
    #: The split of the top-level JSON figures (the goals: evaluation; a development-only run:
    #: development).
    headline: str = "evaluation"

    def add(self, by_scoring: dict[str, SessionScore]) -> None:
        for scoring, score in by_scoring.items():
            self.scores[scoring].append(score)

    def sessions(
        self, split: str | None = "evaluation", scoring: str = "aligned"
    ) -> list[SessionScore]:
        """The tested sessions of ``split`` (None: all) under ``scoring``."""
        return [
            s for s in self.scores[scoring] if split is None or split_of_session(s.session) == split
        ]

    def summary(self, split: str | None = "evaluation", scoring: str = "aligned") -> dict:
        skipped = [
            s for s in self.skipped if split is None or split_of_session(s["session"]) == split
        ]
        return summarise(self.sessions(split, scoring)) | {"skipped": skipped}

    def to_dict(self) -> dict:
        """The headline split's aligned summary at the top (evaluation unless a development-only
        run), the rest beside it."""

        def both(split: str) -> dict:
            return self.summary(split) | {"prompt_aligned": self.summary(split, "prompt")}

        prompt = {s.session: s for s in self.scores["prompt"]}
        return {
            "protocol": self.protocol,
            "config": self.config,
            "scoring": "aligned",
            "split": self.headline,
            **both(self.headline),
            "by_split": {split: both(split) for split in SPLITS},
            "sessions": [
                s.to_dict()
                | {
                    "split": split_of_session(s.session),
                    "prompt_aligned": prompt[s.session].to_dict(),
                }
                for s in self.scores["aligned"]
            ],
        }


def within_session_model(
    session: Session,
    config: DetectorConfig,
    fraction: float = DEFAULT_CALIBRATION_FRACTION,
    ceiling: bool = False,
) -> tuple[GraspModel, list[Segment], Parts]:
    """The within-session protocol's model of ``session`` (fitted on its calibration part, or with
    ``ceiling`` on its test part), the test part and where it lies in the session's files;
    ModelError if the model cannot be fitted."""
    calibration, test = session.split(fraction)
    parts = [(len(c), len(c) + len(t)) for c, t in zip(calibration, test)]
    return (
        train(
            test if ceiling else calibration, config, sources=[session.name], cross_validate=False
        ),
        test,
        parts,
    )


def within_session(
    sessions: list[Session],
    config: DetectorConfig,
    config_name: str,
    fraction: float = DEFAULT_CALIBRATION_FRACTION,
    progress: Progress | None = None,
    ceiling: bool = False,
) -> BenchResult:
    """Calibrate on the first ``fraction`` of every file, test on the rest
    (``ceiling``: fit on the test part)."""
    result = BenchResult(CEILING if ceiling else "within-session", config_name)
    for session in sessions:
        try:
            model, _, parts = within_session_model(session, config, fraction, ceiling)
        except ModelError as exc:
            result.skipped.append(
                {
                    "session": session.name,
                    "reason": f"{'test' if ceiling else 'calibration'} part: {exc}",
                }
            )
        else:
            result.add(evaluate(model, session, parts))
        if progress:
            progress(session.name)
    return result


def recalibration_part(session: Session) -> tuple[Segment, Parts]:
    """The start of the session's squeeze file up to the end of its RECALIBRATION_SQUEEZES-th
    squeeze (at most RECALIBRATION_MAX_S), and the parts of the session tested after it;
    ModelError if the file has fewer squeezes."""
    *_, squeezes = session.segments
    falls = np.flatnonzero(squeezes.grip[:-1] & ~squeezes.grip[1:]) + 1
    limit = int(RECALIBRATION_MAX_S * squeezes.sample_rate_hz)
    if len(falls) < RECALIBRATION_SQUEEZES or falls[RECALIBRATION_SQUEEZES - 1] > limit:
        raise ModelError(
            f"{squeezes.name}: fewer than {RECALIBRATION_SQUEEZES} "
            f"squeezes in its first {RECALIBRATION_MAX_S:g} s"
        )
    cut = int(falls[RECALIBRATION_SQUEEZES - 1])
    return _cut(squeezes, 0, cut), [*whole(session)[:-1], (cut, len(squeezes))]


def cross_session(
    sessions: list[Session],
    config: DetectorConfig,
    config_name: str,
    progress: Progress | None = None,
    recalibrate: bool = False,
    adapt_l2: float = ADAPT_L2,
) -> BenchResult:
    """Train on each participant's first session, test on the others
    (``recalibrate``: adapted first)."""
    result = BenchResult("recalibrated" if recalibrate else "cross-session", config_name)
    by_participant: dict[str, list[Session]] = defaultdict(list)
    for session in sessions:
        by_participant[session.participant].append(session)
    for own in by_participant.values():
        own = sorted(own, key=lambda s: session_key(s.name))
        first, others = own[0], own[1:]
        if not others:
            result.skipped.append(
                {"session": first.name, "reason": "participant has a single session"}
            )
        else:
            try:
                model = train(
                    list(first.segments), config, sources=[first.name], cross_validate=False
                )
            except ModelError as exc:
                result.skipped.extend(
                    {"session": s.name, "reason": f"training session {first.name}: {exc}"}
                    for s in others
                )
            else:
                for s in others:
                    try:
                        tested, parts = model, whole(s)
                        if recalibrate:
                            calibration, parts = recalibration_part(s)
                            tested = adapt(
                                model,
                                [calibration],
                                adapt_l2,
                                sources=[s.name],
                                cross_validate=False,
                            )
                    except ModelError as exc:
                        result.skipped.append(
                            {"session": s.name, "reason": f"recalibration: {exc}"}
                        )
                    else:
                        result.add(evaluate(tested, s, parts))
        if progress:
            for s in own:
                progress(s.name)
    return result


def run_protocol(
    protocol: str,
    sessions: list[Session],
    config: DetectorConfig,
    config_name: str,
    fraction: float = DEFAULT_CALIBRATION_FRACTION,
    progress: Progress | None = None,
) -> BenchResult:
    if protocol == "within-session":
        return within_session(sessions, config, config_name, fraction, progress)
    if protocol in ("cross-session", "recalibrated"):
        return cross_session(
            sessions, config, config_name, progress, recalibrate=protocol == "recalibrated"
        )
    if protocol == CEILING:
        return within_session(sessions, config, config_name, fraction, progress, ceiling=True)
    raise ValueError(
        f"unknown protocol {protocol!r}: choose one of {', '.join(PROTOCOLS + (CEILING,))}"
    )
