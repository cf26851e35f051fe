"""Benchmark protocols over a folder of sessions, scored as in :mod:`services.emg.scoring`.

- ``within-session``: per session, calibrate on the first ``fraction`` (time order) of each of
  its files, test on the rest of them.
- ``cross-session``: per participant, train on the first session (lowest number), test on each
  of the participant's other sessions (all of each).

``within-session-ceiling`` is a diagnostic, not a protocol: the same test parts as
``within-session``, scored by a model fitted on the test part itself. It is an optimistic bound
for the configuration: where it stays low, the labels (the person's reaction to the prompts),
not the calibration, limit the score.

A session whose calibration part lacks a class (or a participant with a single session, for
cross-session) is reported in ``skipped`` with the reason, not scored.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from services.emg.dataset import Segment, Session
from services.emg.decision import make_decision, run
from services.emg.features import window_features
from services.emg.configs import DetectorConfig
from services.emg.model import GraspModel, ModelError, train
from services.emg.scoring import CEILING, PROTOCOLS, SessionScore, score_session

DEFAULT_CALIBRATION_FRACTION = 0.4

Progress = Callable[[str], None]


def decisions(model: GraspModel, probabilities: np.ndarray, decision: str | None = None) -> np.ndarray:
    """Causal decisions of ``model``'s rule (or ``decision``), from reset, over time-ordered probabilities."""
    return run(make_decision(decision or model.decision, model.decision_period_s), probabilities)


def decide(model: GraspModel, segment: Segment, decision: str | None = None) -> np.ndarray:
    """Causal per-window decisions of ``model`` over one segment (decision rule from reset)."""
    return decisions(model, model.probabilities(window_features(segment.emg, model.features)), decision)


def evaluate(model: GraspModel, name: str, segments: list[Segment], decision: str | None = None) -> SessionScore:
    """Score ``model`` on the labelled ``segments`` of one session."""
    closed = [decide(model, s, decision) for s in segments]
    return score_session(name, segments, closed, model.features)


@dataclass
class BenchResult:
    """Per-session scores of one protocol and configuration, and their summary."""

    protocol: str
    config: str
    sessions: list[SessionScore] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)

    def summary(self) -> dict:
        return summarise(self.sessions) | {"skipped": self.skipped}

    def to_dict(self) -> dict:
        return {"protocol": self.protocol, "config": self.config, **self.summary(),
                "sessions": [s.to_dict() for s in self.sessions]}


def _median(values: list[float]) -> float | None:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return float(np.median(values)) if values else None


def summarise(scores: list[SessionScore]) -> dict:
    """Top-level numbers of the bench over tested sessions."""
    accuracies = [s.balanced_accuracy for s in scores if not math.isnan(s.balanced_accuracy)]
    return {
        "tested": len(scores),
        "median_balanced_accuracy": _median(accuracies),
        "p10_balanced_accuracy": float(np.percentile(accuracies, 10)) if accuracies else None,
        "median_false_close_rate": _median([s.false_close_rate for s in scores]),
        "median_onset_latency_ms": _median([s.onset_latency_ms for s in scores]),
        "missed_onsets": sum(s.missed_onsets for s in scores),
        "onsets": sum(s.onsets for s in scores),
        "decision_switches": sum(s.decision_switches for s in scores),
        "label_switches": sum(s.label_switches for s in scores),
    }


def within_session_model(session: Session, config: DetectorConfig, fraction: float = DEFAULT_CALIBRATION_FRACTION,
                         ceiling: bool = False) -> tuple[GraspModel, list[Segment]]:
    """The within-session protocol's model of ``session`` (fitted on its calibration part, or with
    ``ceiling`` on its test part) and the test part it is scored on; ModelError if it cannot be fitted."""
    calibration, test = session.split(fraction)
    return train(test if ceiling else calibration, config, sources=[session.name], cross_validate=False), test


def within_session(
    sessions: list[Session],
    config: DetectorConfig,
    config_name: str,
    fraction: float = DEFAULT_CALIBRATION_FRACTION,
    progress: Progress | None = None,
    ceiling: bool = False,
) -> BenchResult:
    """Calibrate on the first ``fraction`` of every file, test on the rest (``ceiling``: fit on the test part)."""
    result = BenchResult(CEILING if ceiling else "within-session", config_name)
    for session in sessions:
        try:
            model, test = within_session_model(session, config, fraction, ceiling)
        except ModelError as exc:
            result.skipped.append({"session": session.name, "reason": f"{'test' if ceiling else 'calibration'} part: {exc}"})
        else:
            result.sessions.append(evaluate(model, session.name, test))
        if progress:
            progress(session.name)
    return result


def cross_session(
    sessions: list[Session], config: DetectorConfig, config_name: str, progress: Progress | None = None
) -> BenchResult:
    result = BenchResult("cross-session", config_name)
    by_participant: dict[str, list[Session]] = defaultdict(list)
    for session in sessions:
        by_participant[session.participant].append(session)
    for participant, own in by_participant.items():
        own = sorted(own, key=lambda s: int(s.session) if s.session.isdigit() else s.session)
        first, others = own[0], own[1:]
        if not others:
            result.skipped.append({"session": first.name, "reason": "participant has a single session"})
        else:
            try:
                model = train(list(first.segments), config, sources=[first.name], cross_validate=False)
            except ModelError as exc:
                result.skipped.extend(
                    {"session": s.name, "reason": f"training session {first.name}: {exc}"} for s in others
                )
            else:
                result.sessions.extend(evaluate(model, s.name, list(s.segments)) for s in others)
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
    if protocol == "cross-session":
        return cross_session(sessions, config, config_name, progress)
    if protocol == CEILING:
        return within_session(sessions, config, config_name, fraction, progress, ceiling=True)
    raise ValueError(f"unknown protocol {protocol!r}: choose one of {', '.join(PROTOCOLS + (CEILING,))}")
