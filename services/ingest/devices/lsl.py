"""Lab Streaming Layer: the armbands' streams, read as a device (inlet) or offered to LabRecorder
(outlets).

Stream layout (``<prefix>`` defaults to ``armband``; both directions use it)

    ==================  ==========  ========  ==========  =======  =================================
    name                type        channels  rate [Hz]   format   content
    ==================  ==========  ========  ==========  =======  =================================
    <prefix>-upper      Quaternion  4         50          float32  qw, qx, qy, qz: upper-arm band
    <prefix>-forearm    Quaternion  4         50          float32  qw, qx, qy, qz: forearm band
    <prefix>-emg        EMG         8         200         int16    e1..e8: forearm sEMG, Myo counts
    ==================  ==========  ========  ==========  =======  =================================

One stream per band, not one 8-channel stream for both: the two bands sample on their own
clocks, and each sample keeps its own timestamp. Quaternions are (w, x, y, z) of the band w.r.t.
its own inertial frame (not yet aligned with the shoulder frame), as on ``imu/<band>``. The
channel labels, units and the band are in each stream's ``desc`` (``channels/channel/label``,
``band``), which LabRecorder stores in the XDF header. An EMG inlet also accepts float channel
formats: values are rounded and clipped to the int8 range.

Clocks: LSL timestamps are seconds of ``pylsl.local_clock()`` (a monotonic clock); the inlet
asks for clock synchronisation (``proc_clocksync``), so remote timestamps arrive in this host's
local clock, and converts them to epoch nanoseconds with the offset between ``time.time_ns()``
and ``local_clock()``, re-measured every ``OFFSET_REFRESH_S``. The outlets do the reverse.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter

import numpy as np

from common.counters import Counters
from common.device import BandSample, Device, EmgChunk, Reading
from schemas.messages import QUATERNION_NORM_TOLERANCE, Band

log = logging.getLogger(__name__)

DEFAULT_PREFIX = "armband"
IMU_TYPE, EMG_TYPE = "Quaternion", "EMG"
QUATERNION_LABELS = ("qw", "qx", "qy", "qz")
EMG_LABELS = tuple(f"e{i}" for i in range(1, 9))
IMU_RATE_HZ, EMG_RATE_HZ = 50.0, 200.0
#: Most samples in one EmgChunk (the EmgFrame limit).
MAX_FRAME_SAMPLES = 64
#: How often the epoch - LSL clock offset is re-measured [s].
OFFSET_REFRESH_S = 10.0


def stream_name(prefix: str, kind: str) -> str:
    """``<prefix>-upper``, ``<prefix>-forearm`` or ``<prefix>-emg``."""
    return f"{prefix}-{kind}"


def epoch_minus_lsl_ns() -> int:
    """time.time_ns() - local_clock() [ns], read back to back (bracketed, the midpoint)."""
    import pylsl

    before = pylsl.local_clock()
    now_ns = time.time_ns()
    after = pylsl.local_clock()
    return now_ns - int(round((before + after) / 2 * 1e9))


def stream_info(prefix: str, kind: str, source_id: str):
    """The pylsl.StreamInfo of one stream of the layout, with its channel description."""
    import pylsl

    if kind == "emg":
        info = pylsl.StreamInfo(
            stream_name(prefix, kind),
            EMG_TYPE,
            len(EMG_LABELS),
            EMG_RATE_HZ,
            pylsl.cf_int16,
            source_id,
        )
        labels, unit, channel_type = EMG_LABELS, "counts", "EMG"
    else:
        info = pylsl.StreamInfo(
            stream_name(prefix, kind),
            IMU_TYPE,
            len(QUATERNION_LABELS),
            IMU_RATE_HZ,
            pylsl.cf_float32,
            source_id,
        )
        labels, unit, channel_type = QUATERNION_LABELS, "normalized", "Orientation"
    desc = info.desc()
    desc.append_child_value("band", "forearm" if kind == "emg" else kind)
    desc.append_child_value(
        "frame",
        "band orientation w.r.t. its own inertial frame"
        if kind != "emg"
        else "raw sEMG, Myo counts in [-128, 127]",
    )
    desc.append_child("acquisition").append_child_value("manufacturer", "Thalmic Labs (Myo)")
    channels = desc.append_child("channels")
    for label in labels:
        channel = channels.append_child("channel")
        channel.append_child_value("label", label)
        channel.append_child_value("unit", unit)
        channel.append_child_value("type", channel_type)
    return info


class LslOutlets:
    """Our band and EMG streams as LSL outlets (for LabRecorder). Thread-safe."""

    def __init__(self, prefix: str = DEFAULT_PREFIX, source_id: str = "armband-teleop"):
        import pylsl

        self._outlets = {
            kind: pylsl.StreamOutlet(stream_info(prefix, kind, f"{source_id}/{kind}"))
            for kind in ("upper", "forearm", "emg")
        }
        self._locks = {kind: threading.Lock() for kind in self._outlets}
        self._offset_ns = epoch_minus_lsl_ns()
        self._offset_at = time.monotonic()
        self.pushed: Counter[str] = Counter()

    def _lsl_s(self, epoch_ns) -> np.ndarray | float:
        if time.monotonic() - self._offset_at > OFFSET_REFRESH_S:
            self._offset_ns, self._offset_at = epoch_minus_lsl_ns(), time.monotonic()
        return (np.asarray(epoch_ns, dtype=np.int64) - self._offset_ns) / 1e9

    def push_imu(self, band: Band, source_ts_ns: int, quaternion) -> None:
        kind = band.value
        with self._locks[kind]:
            self._outlets[kind].push_sample(
                [float(c) for c in quaternion], float(self._lsl_s(source_ts_ns))
            )
            self.pushed[kind] += 1

    def push_emg(self, source_ts_ns: int, samples, sample_rate_hz: float) -> None:
        """``samples`` (n, 8) counts, the last at ``source_ts_ns``; earlier ones 1 / rate apart."""
        samples = np.asarray(samples, dtype=np.int16).reshape(-1, len(EMG_LABELS))
        n = len(samples)
        stamps_ns = source_ts_ns - np.arange(n - 1, -1, -1, dtype=np.int64) * int(
            round(1e9 / sample_rate_hz)
        )
        with self._locks["emg"]:
            self._outlets["emg"].push_chunk(samples.tolist(), self._lsl_s(stamps_ns).tolist())
            self.pushed["emg"] += n

    def close(self) -> None:
        self._outlets.clear()  # pylsl destroys each outlet with its object


class LslInlet(Device):
    """Reads the layout's streams from the network: resolves them by name on :meth:`connect`.

    The band streams are required (ConnectionError if either cannot be resolved within
    ``resolve_timeout_s``); the EMG stream is optional unless ``require_emg``.
    """

    COUNTERS = Counters(
        link=["lsl_bad_quaternion_*", "lsl_not_newer_*"],
        count=["lsl_upper", "lsl_forearm", "lsl_emg"],
    )

    name = "lsl"

    def __init__(
        self,
        prefix: str = DEFAULT_PREFIX,
        resolve_timeout_s: float = 5.0,
        require_emg: bool = False,
    ):
        super().__init__()
        self.prefix = prefix
        self.resolve_timeout_s = resolve_timeout_s
        self.require_emg = require_emg
        self._inlets: dict[str, object] = {}
        self._rates: dict[str, float] = {}
        self._last_ts = {Band.UPPER: 0, Band.FOREARM: 0, "emg": 0}
        self._offset_ns = 0
        self._offset_at = 0.0
        self.counts: Counter[str] = Counter()

    def _open(self, kind: str, stream_type: str, channels: int, required: bool) -> None:
        import pylsl

        name = stream_name(self.prefix, kind)
        found = pylsl.resolve_byprop("name", name, minimum=1, timeout=self.resolve_timeout_s)
        if not found:
            if required:
                raise ConnectionError(
                    f"no LSL stream named {name!r} found within {self.resolve_timeout_s:g} s"
                )
            log.warning("no LSL stream named %r: streaming without it", name)
            return
        info = found[0]
        if info.type() != stream_type or info.channel_count() != channels:
            raise ConnectionError(
                f"LSL stream {name!r} has type {info.type()!r} with {info.channel_count()} "
                f"channels; expected {stream_type!r} with {channels}"
            )
        inlet = pylsl.StreamInlet(info, max_buflen=10, processing_flags=pylsl.proc_clocksync)
        inlet.open_stream(timeout=self.resolve_timeout_s)
        self._inlets[kind] = inlet
        self._rates[kind] = info.nominal_srate() or (EMG_RATE_HZ if kind == "emg" else IMU_RATE_HZ)
        log.info(
            "LSL inlet %r (%s, %d channels, %g Hz) from %s",
            name,
            stream_type,
            channels,
            self._rates[kind],
            info.hostname(),
        )

    def connect(self) -> None:
        try:
            self._open("upper", IMU_TYPE, len(QUATERNION_LABELS), required=True)
            self._open("forearm", IMU_TYPE, len(QUATERNION_LABELS), required=True)
            self._open("emg", EMG_TYPE, len(EMG_LABELS), required=self.require_emg)
        except Exception:
            self.disconnect()
            raise
        self._refresh_offset()
        self.is_connected = True

    def _refresh_offset(self) -> None:
        self._offset_ns, self._offset_at = epoch_minus_lsl_ns(), time.monotonic()

    def _epoch_ns(self, lsl_s) -> np.ndarray:
        return np.round(np.asarray(lsl_s, dtype=float) * 1e9).astype(np.int64) + self._offset_ns

    def read(self) -> Reading:
        if time.monotonic() - self._offset_at > OFFSET_REFRESH_S:
            self._refresh_offset()
        reading = Reading()
        for band in (Band.UPPER, Band.FOREARM):
            samples, stamps = self._inlets[band.value].pull_chunk(timeout=0.0)
            for q, ts in zip(samples, self._epoch_ns(stamps).tolist()):
                self._add_band_sample(reading, band, q, ts)
        if "emg" in self._inlets:
            samples, stamps = self._inlets["emg"].pull_chunk(timeout=0.0)
            if samples:
                self._add_emg(reading, np.asarray(samples, dtype=float), self._epoch_ns(stamps))
        return reading

    def _add_band_sample(self, reading: Reading, band: Band, q, ts: int) -> None:
        q = np.asarray(q, dtype=float)
        norm = float(np.linalg.norm(q))
        if not np.all(np.isfinite(q)) or abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            self.counts[f"lsl_bad_quaternion_{band.value}"] += 1
            return
        if ts <= self._last_ts[band]:
            self.counts[f"lsl_not_newer_{band.value}"] += 1
            return
        self._last_ts[band] = ts
        self.counts[f"lsl_{band.value}"] += 1
        reading.imu.append(BandSample(band, ts, q / norm))

    def _add_emg(self, reading: Reading, samples: np.ndarray, stamps_ns: np.ndarray) -> None:
        keep = stamps_ns > self._last_ts["emg"]
        self.counts["lsl_not_newer_emg"] += int(np.count_nonzero(~keep))
        samples, stamps_ns = samples[keep], stamps_ns[keep]
        if not len(samples):
            return
        counts = np.clip(np.round(np.nan_to_num(samples)), -128, 127).astype(np.int8)
        for start in range(0, len(counts), MAX_FRAME_SAMPLES):
            frame = counts[start : start + MAX_FRAME_SAMPLES]
            last_ts = int(stamps_ns[start + len(frame) - 1])
            reading.emg.append(EmgChunk(last_ts, frame, self._rates["emg"]))
        self._last_ts["emg"] = int(stamps_ns[-1])
        self.counts["lsl_emg"] += len(counts)

    def disconnect(self) -> None:
        for inlet in self._inlets.values():
            inlet.close_stream()
        self._inlets.clear()
        self.is_connected = False

    def counters(self) -> dict[str, int]:
        return dict(self.counts)
