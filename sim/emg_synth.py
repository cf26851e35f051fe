"""Synthetic 8-channel forearm sEMG, like the Myo's raw stream (int8 counts at 200 Hz).

Per channel: band-limited Gaussian noise (Butterworth band-pass, 20-90 Hz at fs = 200 Hz) scaled by
an envelope that follows the grip intent:

- rest: ``rest_std`` counts, plus occasional small movements (bursts of ``twitch_std`` counts, about
  ``twitch_rate_hz`` per second, ``twitch_s`` long);
- fist: ``fist_std`` counts times a per-channel gain (the muscles under the electrodes differ);
- changes of intent ramp over ``onset_s`` (raised cosine), the time a squeeze takes to build up.

The sum is rounded and clipped to int8 [-128, 127]. Samples must be generated in order; the
filter state carries across calls, so the signal does not depend on how it is chunked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

CHANNELS = 8
EMG_RATE_HZ = 200.0


@dataclass(frozen=True)
class EmgParams:
    rest_std: float = 2.0  # counts
    twitch_std: float = 8.0  # counts
    twitch_rate_hz: float = 0.3  # small movements per second at rest
    twitch_s: float = 0.25  # duration of one [s]
    fist_std: float = 40.0  # counts, before the per-channel gain
    gain_range: tuple[float, float] = (0.5, 1.5)  # per-channel gain of the fist activity
    onset_s: float = 0.1  # ramp between rest and fist [s]
    band_hz: tuple[float, float] = (20.0, 90.0)  # band-pass of the noise [Hz]


class EmgSynth:
    def __init__(
        self,
        rng: np.random.Generator,
        params: EmgParams = EmgParams(),
        rate_hz: float = EMG_RATE_HZ,
    ):
        self.params = params
        self.rate_hz = rate_hz
        self._rng = rng
        self._gain = rng.uniform(*params.gain_range, CHANNELS)
        self._b, self._a = signal.butter(2, params.band_hz, btype="bandpass", fs=rate_hz)
        # Unit-variance output: the band-pass passes only part of white noise's power.
        _, h = signal.freqz(self._b, self._a, worN=4096)
        self._norm = 1.0 / np.sqrt(np.mean(np.abs(h) ** 2))
        self._zi = np.zeros((max(len(self._a), len(self._b)) - 1, CHANNELS))
        # A standard normal draw above this starts a small movement (probability rate / fs).
        self._twitch_threshold = float(stats.norm.isf(params.twitch_rate_hz / rate_hz))
        self._activation = 0.0  # 0 = rest, 1 = fist
        self._twitch_left = 0  # samples of the current small movement

    def generate(self, intent: np.ndarray) -> np.ndarray:
        """(n, 8) int8 counts for the next n samples, given the grip intent of each (bool (n,))."""
        p = self.params
        n = len(intent)
        step = 1.0 / max(1.0, p.onset_s * self.rate_hz)
        # One row of draws per sample (8 channels' noise + the twitch trigger): the random stream,
        # hence the signal, does not depend on how the samples are chunked.
        draws = self._rng.standard_normal((n, CHANNELS + 1))
        activation = np.empty(n)
        twitch = np.zeros(n)
        for i, squeeze in enumerate(intent):
            target = 1.0 if squeeze else 0.0
            self._activation += np.clip(target - self._activation, -step, step)
            activation[i] = self._activation
            if self._twitch_left == 0 and draws[i, CHANNELS] > self._twitch_threshold:
                self._twitch_left = int(p.twitch_s * self.rate_hz)
            if self._twitch_left:
                twitch[i] = 1.0
                self._twitch_left -= 1
        # Raised-cosine shape of the linear ramp: smooth onset and offset.
        envelope = 0.5 - 0.5 * np.cos(np.pi * activation)
        noise, self._zi = signal.lfilter(self._b, self._a, draws[:, :CHANNELS], axis=0, zi=self._zi)
        rest = np.hypot(p.rest_std, p.twitch_std * twitch)[:, None]
        std = rest * (1 - envelope[:, None]) + p.fist_std * self._gain[None] * envelope[:, None]
        return np.clip(np.round(noise * self._norm * std), -128, 127).astype(np.int8)
