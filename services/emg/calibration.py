"""Labelled calibration recordings from a live EMG stream.

Two ways to know what the person did when:

- :class:`StreamCalibrator` (the service's ``--calibrate-stream``): a plan fixed in advance
  counts from the first sample of the stream, e.g. rest 2.5 s then fist 2.0 s.
- :func:`label_by_schedule` (``teleop emg calibrate``): the person follows prompts shown at known
  wall-clock times; each sample is labelled by the prompt on screen at its source time.

Either way the segment's labels follow the plan, and the settle rule of the scoring (skip 0.5 s
after each change) picks the windows used for training.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.myo_readings import Segment, samples_since_change

PHASES = ("rest", "fist")


def parse_plan(text: str) -> list[tuple[str, float]]:
    """``"rest:2.5,fist:2.0"`` -> [("rest", 2.5), ("fist", 2.0)]; phases in stream order."""
    plan = []
    for part in text.split(","):
        label, sep, seconds = part.strip().partition(":")
        if not sep or label not in PHASES:
            raise ValueError(
                f"calibration phase must be rest:SECONDS or fist:SECONDS, got {part!r}"
            )
        try:
            duration = float(seconds)
        except ValueError:
            raise ValueError(f"calibration phase {part!r}: {seconds!r} is not a number") from None
        if not duration > 0:
            raise ValueError(f"calibration phase {part!r}: duration must be positive")
        plan.append((label, duration))
    if {label for label, _ in plan} != set(PHASES):
        raise ValueError(f"calibration plan {text!r} needs both rest and fist phases")
    return plan


class StreamCalibrator:
    """Collects the first samples of a stream and labels them by a plan (seconds from sample 0).

    The start of the stream is not a change (the person is already doing the first phase).
    """

    def __init__(self, plan: list[tuple[str, float]], sample_rate_hz: float, channels: int = 8):
        self.sample_rate_hz = sample_rate_hz
        counts = [int(round(seconds * sample_rate_hz)) for _, seconds in plan]
        self._grip = np.concatenate(
            [np.full(n, label == "fist") for (label, _), n in zip(plan, counts)]
        )
        self._samples = np.zeros((len(self._grip), channels))
        self._filled = 0

    @property
    def needed(self) -> int:
        return len(self._grip)

    @property
    def done(self) -> bool:
        return self._filled >= self.needed

    def push(self, samples: np.ndarray) -> None:
        take = min(len(samples), self.needed - self._filled)
        self._samples[self._filled : self._filled + take] = samples[:take]
        self._filled += take

    def segment(self) -> Segment:
        if not self.done:
            raise ValueError(f"calibration incomplete: {self._filled}/{self.needed} samples")
        return Segment(
            "stream-calibration", self._samples.copy(), self._grip.copy(), self.sample_rate_hz
        )


@dataclass(frozen=True)
class Prompt:
    label: str  # "rest" or "fist"
    start_ns: int  # wall-clock time the prompt appeared [ns since epoch]
    end_ns: int


def prompt_schedule(start_ns: int, relax_s: float, squeeze_s: float, repeats: int) -> list[Prompt]:
    """Relax, squeeze, relax, squeeze, ... from ``start_ns``."""
    prompts, t = [], start_ns
    for _ in range(repeats):
        for label, seconds in (("rest", relax_s), ("fist", squeeze_s)):
            prompts.append(Prompt(label, t, t + int(seconds * 1e9)))
            t += int(seconds * 1e9)
    return prompts


def label_by_schedule(
    samples: np.ndarray, sample_ts_ns: np.ndarray, prompts: list[Prompt], sample_rate_hz: float
) -> Segment:
    """The samples shown a prompt, in time order, labelled by it.

    The first prompt counts as a change too: the person reacts to it like to every other.
    """
    order = np.argsort(sample_ts_ns, kind="stable")
    samples, ts = np.asarray(samples)[order], np.asarray(sample_ts_ns)[order]
    keep = (ts >= prompts[0].start_ns) & (ts < prompts[-1].end_ns)
    samples, ts = samples[keep], ts[keep]
    starts = np.array([p.start_ns for p in prompts])
    which = np.searchsorted(starts, ts, side="right") - 1
    grip = np.array([p.label == "fist" for p in prompts])[which]
    # Prepending the opposite label makes sample 0 a change for the settle rule.
    since = (
        samples_since_change(np.r_[not grip[0], grip])[1:] if len(grip) else np.zeros(0, np.int64)
    )
    return Segment("live-calibration", samples, grip, sample_rate_hz, since)
