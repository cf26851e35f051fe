"""Sampling instants of a band's samples, estimated from their host arrival times.

A band (a Myo over Bluetooth LE) samples at a steady rate on its own clock, but the host sees each
sample only when it arrives: later by a delay that varies (radio, connection events, the host's
scheduling), sometimes two at once, sometimes not at all. The arrival stamps are therefore a poor
time axis for a filter that steps with the sample spacing. The sampling instants, up to the
link's smallest delay, lie on the lower envelope of the arrivals: no sample can arrive before it
was taken plus that delay. :class:`SampleClock` follows that envelope, on the host's clock:

    ŝ_k = ŝ_{k-1} + T + c_k,   c_k = min(lateness of the last ``window`` arrivals) >= 0,
    ŝ_k = τ_k                   if the sample arrived before ŝ_{k-1} + T (we were late)

with T the nominal sample period and lateness τ_i − ŝ_i. One late sample does not move the
estimate (the window's minimum ignores it); a lost sample leaves the chain one period behind every
later arrival, and the next ``window`` arrivals move it forward; a band clock slower or faster than
the host's is followed the same way (creep forward, or clamp back). What remains is the link's
smallest delay, which no host-side estimate can see (there is no common clock): the filters add
it as a known latency of their own (``BestParams.sensor_latency_s``).
"""

from __future__ import annotations

from collections import deque

#: The Myo's IMU rate [Hz] (its protocol: 50 Hz orientation, accelerometer and gyroscope).
DEFAULT_RATE_HZ = 50.0
#: Arrivals whose smallest lateness moves the estimate forward (5 at 50 Hz: 0.1 s).
DEFAULT_WINDOW = 5
#: An arrival gap longer than this restarts the estimate [s] (the stream paused or reconnected).
RESTART_GAP_S = 0.5


class SampleClock:
    """Estimated sampling instant [ns, host clock] of each arrival of one band (module doc)."""

    def __init__(self, rate_hz: float = DEFAULT_RATE_HZ, window: int = DEFAULT_WINDOW):
        if not rate_hz > 0 or window < 1:
            raise ValueError(f"rate must be positive and window >= 1, got {rate_hz}, {window}")
        self.period_ns = int(round(1e9 / rate_hz))
        self.window = window
        self._restart_ns = int(RESTART_GAP_S * 1e9)
        self._estimate_ns: int | None = None
        self._last_arrival_ns = 0
        self._lateness: deque[int] = deque(maxlen=window)  # τ_i − ŝ_i of the last arrivals [ns]

    def retime(self, arrival_ns: int) -> int:
        """The sampling instant estimated for a sample that arrived at ``arrival_ns``."""
        if self._estimate_ns is None or arrival_ns - self._last_arrival_ns > self._restart_ns:
            self._estimate_ns = arrival_ns
            self._lateness.clear()
        else:
            predicted = self._estimate_ns + self.period_ns
            lateness = arrival_ns - predicted
            if lateness < 0:  # arrived before the chain's next instant: the chain was late
                self._lateness = deque((x - lateness for x in self._lateness), maxlen=self.window)
                lateness, predicted = 0, arrival_ns
            self._lateness.append(lateness)
            correction = min(self._lateness) if len(self._lateness) == self.window else 0
            self._lateness = deque((x - correction for x in self._lateness), maxlen=self.window)
            self._estimate_ns = predicted + correction
        self._last_arrival_ns = arrival_ns
        return self._estimate_ns
