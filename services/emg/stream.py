"""Streaming grasp recognition: ring buffer, one decision every hop, atomic model switch.

Pure logic (no I/O), used by the emg service and testable without a bus. Samples arrive in
frames of 1..64; each sample carries a time stamp [ns]. Every ``hop`` samples, once a full window
is buffered, the detector computes the window's features, P(contraction) and the gripper
decision, stamped with the newest sample's time.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from services.emg.decision import Decision, make_decision
from services.emg.features import window_features
from services.emg.model import GraspModel


class RingBuffer:
    """The last ``capacity`` samples of ``channels`` channels.

    Each sample is written twice (at i and i + capacity), so the newest n samples are always
    one contiguous slice: reading a window costs no copy or modular indexing.
    """

    def __init__(self, capacity: int, channels: int):
        self.capacity = capacity
        self._data = np.zeros((2 * capacity, channels), dtype=np.float64)
        self._next = 0
        self.count = 0  # samples held, at most capacity

    def push(self, samples: np.ndarray) -> None:
        samples = samples[-self.capacity :]
        rows = (self._next + np.arange(len(samples))) % self.capacity
        self._data[rows] = samples
        self._data[rows + self.capacity] = samples
        self._next = (self._next + len(samples)) % self.capacity
        self.count = min(self.capacity, self.count + len(samples))

    def latest(self, n: int) -> np.ndarray:
        """The newest ``n`` samples, oldest first (a view; do not keep it)."""
        if n > self.count:
            raise ValueError(f"only {self.count} samples buffered, {n} requested")
        end = self._next + self.capacity
        return self._data[end - n : end]

    def clear(self) -> None:
        self.count = 0


@dataclass(frozen=True)
class GripDecision:
    source_ts_ns: int  # time of the newest sample of the window
    probability: float  # P(contraction | X), eq. (9)
    closed: bool
    decide_ns: int  # how long features and inference took [ns]


class _Active:
    """A model and its (stateful) decision rule, swapped as one object."""

    def __init__(self, model: GraspModel, decision: Decision):
        self.model = model
        self.decision = decision


class GraspStream:
    """Turns a sample stream into grip decisions with whichever model is active.

    ``set_model`` may be called from another thread at any time: the switch happens between
    two frames, the new model's decision rule starts open, and the buffered samples are kept
    (so the new model can decide at its next hop if its window is already buffered).
    """

    def __init__(
        self, channels: int = 8, capacity: int = 4096, decision_override: str | None = None
    ):
        self.channels = channels
        self.buffer = RingBuffer(capacity, channels)
        self.decision_override = decision_override
        self._active: _Active | None = None
        self._lock = threading.Lock()
        self._since_decision = 0

    @property
    def model(self) -> GraspModel | None:
        active = self._active
        return active.model if active else None

    def set_model(self, model: GraspModel) -> None:
        if model.features.window > self.buffer.capacity:
            raise ValueError(
                f"model window {model.features.window} exceeds the buffer ({self.buffer.capacity})"
            )
        decision = make_decision(self.decision_override or model.decision, model.decision_period_s)
        with self._lock:
            self._active = _Active(model, decision)
            self._since_decision = 0

    def push(self, samples: np.ndarray, sample_ts_ns: np.ndarray) -> list[GripDecision]:
        """Add samples (n, channels) with their time stamps; return the decisions now due."""
        with self._lock:
            active = self._active
            out: list[GripDecision] = []
            if active is None:
                self.buffer.push(samples)
                return out
            hop, window = active.model.features.hop, active.model.features.window
            start = 0
            while start < len(samples):
                take = min(hop - self._since_decision, len(samples) - start)
                self.buffer.push(samples[start : start + take])
                self._since_decision += take
                start += take
                if self._since_decision == hop:
                    self._since_decision = 0
                    if self.buffer.count >= window:
                        out.append(self._decide(active, int(sample_ts_ns[start - 1])))
            return out

    def _decide(self, active: _Active, ts_ns: int) -> GripDecision:
        t0 = time.perf_counter_ns()
        model = active.model
        features = window_features(self.buffer.latest(model.features.window), model.features)[0]
        probability = model.probability(features)
        closed = active.decision.step(probability)
        return GripDecision(ts_ns, probability, closed, time.perf_counter_ns() - t0)


def sample_times_ns(last_ts_ns: int, n: int, sample_rate_hz: float) -> np.ndarray:
    """Time stamps of n consecutive samples whose last one is at ``last_ts_ns``."""
    return last_ts_ns - np.round((n - 1 - np.arange(n)) * 1e9 / sample_rate_hz).astype(np.int64)
