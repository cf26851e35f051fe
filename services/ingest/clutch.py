"""A hands-free clutch from the forearm band's EMG: a double squeeze, distinct from grasping.

A *squeeze* is a short burst of activity: the envelope (mean |count| over the 8 channels, moving
average over ``envelope_s``) rises above ``on_ratio`` times the rest level and falls below
``off_ratio`` times it again within [``min_squeeze_s``, ``max_squeeze_s``]. A *double squeeze* is
two squeezes whose onsets lie within ``window_s`` (0.6 s), after at least ``quiet_before_s`` of
rest and followed by ``quiet_after_s`` of rest. A grasp is a long activation (longer than
``max_squeeze_s``), so it never makes a squeeze; its onset and the activity during it cannot start
one either (no rest before). The rest level is the ``baseline_quantile`` of the envelope over the
last ``baseline_s``, so it follows each person and each placement of the band.

Each detected double squeeze toggles the clutch (ENGAGE, then DISENGAGE, ...). Pure logic:
``EmgClutch.update(samples, t_last_ns)`` takes consecutive (n, 8) chunks at 200 Hz and returns
the detection times [ns]. Figures on the real recordings: ``teleop bench clutch`` (docs/devices.md).
"""

from __future__ import annotations

from collections import deque
from enum import Enum

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

SAMPLE_RATE_HZ = 200.0


class ClutchParams(BaseModel):
    """Every tunable of the double-squeeze clutch, with units
    (tuned on development participants only)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    envelope_s: float = Field(
        0.1, gt=0, description="moving average of mean |EMG| over the channels [s]"
    )
    baseline_s: float = Field(
        10.0, gt=0, description="rest level: quantile of the envelope over this long [s]"
    )
    baseline_quantile: float = Field(0.2, gt=0, lt=1, description="which quantile is rest")
    min_baseline_counts: float = Field(1.0, gt=0, description="floor of the rest level [counts]")
    on_ratio: float = Field(3.0, gt=1, description="a squeeze starts above this many times rest")
    off_ratio: float = Field(2.0, gt=1, description="and ends below this many times rest")
    min_squeeze_s: float = Field(0.08, gt=0, description="shortest squeeze [s]")
    max_squeeze_s: float = Field(0.45, gt=0, description="longest squeeze; longer is a grasp [s]")
    window_s: float = Field(0.6, gt=0, description="both squeezes' onsets within this [s]")
    quiet_before_s: float = Field(0.5, ge=0, description="rest before the first squeeze [s]")
    quiet_after_s: float = Field(
        0.3, ge=0, description="rest after the second squeeze before it counts [s]"
    )


class _State(Enum):
    UNARMED = "unarmed"  # waiting for quiet_before_s of rest
    ARMED = "armed"
    FIRST = "first"  # in the first squeeze
    BETWEEN = "between"
    SECOND = "second"
    CONFIRM = "confirm"  # after the second squeeze, waiting for quiet_after_s


class EmgClutch:
    """Streaming double-squeeze detector; see the module docstring."""

    def __init__(self, params: ClutchParams = ClutchParams(), rate_hz: float = SAMPLE_RATE_HZ):
        self.params = p = params
        self.dt_ns = int(round(1e9 / rate_hz))
        self._window = max(1, int(round(p.envelope_s * rate_hz)))
        self._tail = np.zeros(0)  # the last window-1 channel means, for a causal moving average
        self._baseline_every = max(1, int(round(0.5 * rate_hz)))
        self._history: deque[float] = deque(
            maxlen=max(1, int(p.baseline_s * rate_hz / 10))
        )  # every 10th sample
        self._since_baseline = 0
        self._count = 0
        self.baseline = p.min_baseline_counts
        self.state = _State.UNARMED
        self._t_state = 0  # sample index when the current state (or rest stretch) began
        self._onset = 0
        self._rest_since = 0
        self._active_since = 0
        self.engaged = False
        self.detections = 0

    def envelope(self, samples: np.ndarray) -> np.ndarray:
        """The causal envelope of a chunk (n,) [counts], continuing the previous chunk's."""
        mean_abs = np.abs(np.asarray(samples, dtype=float)).mean(axis=1)
        joined = np.concatenate([self._tail, mean_abs])
        csum = np.concatenate([[0.0], np.cumsum(joined)])
        n_prev = len(self._tail)
        idx = np.arange(n_prev, len(joined))
        lo = np.maximum(0, idx - self._window + 1)
        env = (csum[idx + 1] - csum[lo]) / (idx + 1 - lo)
        self._tail = joined[-(self._window - 1) :] if self._window > 1 else np.zeros(0)
        return env

    def update(self, samples: np.ndarray, t_last_ns: int) -> list[int]:
        """Feed a chunk (n, 8) whose last sample is at ``t_last_ns``;
        returns detection times [ns]."""
        env = self.envelope(samples)
        n = len(env)
        out = []
        for i, e in enumerate(env.tolist()):
            if self._step(e):
                out.append(t_last_ns - (n - 1 - i) * self.dt_ns)
        return out

    def _step(self, e: float) -> bool:
        p, k = self.params, self._count
        self._count += 1
        if k % 10 == 0:
            self._history.append(e)
        self._since_baseline += 1
        if self._since_baseline >= self._baseline_every:
            self._since_baseline = 0
            self.baseline = max(
                p.min_baseline_counts, float(np.quantile(self._history, p.baseline_quantile))
            )
        on, off = p.on_ratio * self.baseline, p.off_ratio * self.baseline
        rate = 1e9 / self.dt_ns
        resting = e < off
        if not resting:
            if self._rest_since != k:  # the previous sample rested: a burst starts here
                self._active_since = k
            self._rest_since = k + 1
        rest_s = (k + 1 - self._rest_since) / rate
        active_s = 0.0 if resting else (k - self._active_since) / rate
        s = self.state
        if s is _State.UNARMED:
            if rest_s >= p.quiet_before_s:
                self.state = _State.ARMED
        elif s is _State.ARMED:
            if e > on:
                self.state, self._onset = _State.FIRST, self._active_since
            elif active_s > p.max_squeeze_s:
                self.state = _State.UNARMED  # activity that never became a squeeze
        elif s in (_State.FIRST, _State.SECOND):
            length_s = (k - (self._onset if s is _State.FIRST else self._t_state)) / rate
            if length_s > p.max_squeeze_s:
                self.state = _State.UNARMED  # a grasp
            elif resting:
                if length_s < p.min_squeeze_s:
                    self.state = _State.UNARMED  # a twitch
                else:
                    self.state = _State.BETWEEN if s is _State.FIRST else _State.CONFIRM
                    self._t_state = k
        elif s is _State.BETWEEN:
            if (k - self._onset) / rate > p.window_s:
                self.state = _State.UNARMED
            elif e > on:
                self.state, self._t_state = _State.SECOND, self._active_since
        elif s is _State.CONFIRM:
            if not resting:
                self.state = _State.UNARMED  # a third burst, or a grasp follows: not the gesture
            elif (k - self._t_state) / rate >= p.quiet_after_s:
                self.state = _State.UNARMED
                self.detections += 1
                self.engaged = not self.engaged
                return True
        return False
