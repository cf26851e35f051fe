"""Two Myo armbands over Bluetooth LE (bleak): the upper-arm band's IMU,
the forearm band's IMU and EMG.

Each band is chosen by its Bluetooth address (``--upper-address``, ``--forearm-address``). On every
connection the device sets never-sleep, subscribes to the notifications and sets the mode: IMU data
on both bands, raw EMG on the forearm band only (two bands streaming EMG over one adapter lag, and
the upper-arm muscles are not used), classifier off. See ``common.myo_protocol`` for the bytes.

Timestamps
    The band sends no sample clock (neither IMU nor EMG notifications carry a counter or a time),
    so ``source_ts_ns`` is the host's epoch time when the notification arrived: it includes the
    Bluetooth delivery delay (about 10-20 ms, varying by up to a connection interval) and
    notifications that arrive together get nearly equal stamps. Stamps are made strictly increasing
    per band (the kinematics service drops a sample that is not newer than the previous one). An
    EMG chunk (2 samples) is stamped with its arrival, taken as the time of its last sample.

Connection loss
    Each band has its own supervisor: after a drop (reported by the Bluetooth stack, or no IMU
    notification for ``silence_timeout_s``) or a failed attempt it waits and reconnects, the wait
    doubling from ``backoff_initial_s`` up to ``backoff_max_s`` while attempts keep failing. Every
    drop and reconnect is logged and counted (``counters()``: ``myo_<band>_drops``,
    ``_reconnects``, ``_connect_failures``, ...). :meth:`MyoDevice.connect` waits (up to
    ``connect_timeout_s``) for the first connection of both bands and raises ConnectionError
    otherwise; afterwards drops never stop the device, data simply pauses.

On every connection the driver reads and logs the firmware version (0x0201) and refuses a pre-1.0
firmware (:class:`FirmwareError`, not retried), asks for the shortest connection interval the stack
allows, subscribes to battery notifications and, for the forearm band, counts every second in
which EMG arrives below ``EMG_LOW_RATE_HZ`` (``myo_forearm_emg_low_rate_seconds``, warned in the
log). Bands are connected one after the other (BlueZ refuses a connect while another is being set
up): one lock serialises every connection set-up, reconnects included. When the device stops, each
band is put back to normal sleep (``09 01 00``) so that it does not drain.

The radio is behind ``devices.ble`` (one :class:`~services.ingest.devices.ble.BleTransport` per
band): bleak for real bands, the local radio of ``sim``'s simulated bands; tests also pass a fake
radio that drops connections.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.counters import Counters
from common.device import BandSample, Device, EmgChunk, Reading
from common.myo_protocol import (
    BATTERY_CHAR,
    COMMAND_CHAR,
    EMG_CHARS,
    EMG_RATE_HZ,
    FIRMWARE_CHAR,
    IMU_CHAR,
    EmgMode,
    FirmwareVersion,
    ImuMode,
    SleepMode,
    decode_battery,
    decode_emg,
    decode_firmware,
    decode_imu,
    set_mode_command,
    sleep_mode_command,
)
from schemas.messages import QUATERNION_NORM_TOLERANCE, Band
from services.ingest.devices.ble import (
    REQUESTED_MAX_INTERVAL_MS,
    SHORTEST_INTERVAL_MS,
    BleakRadio,
    BleTransport,
    Radio,
    TransportFactory,
)

log = logging.getLogger(__name__)

#: Longest wait for a band to disconnect when the device stops [s].
CLOSE_TIMEOUT_S = 5.0
#: EMG below this rate for a whole second is warned about [samples/s] (the band sends 200).
EMG_LOW_RATE_HZ = 190.0
#: A low EMG rate is logged at most once per this many seconds [s] (every second is counted).
LOW_RATE_LOG_EVERY_S = 10.0


class FirmwareError(ConnectionError):
    """The band's firmware is too old for this driver; not retried."""

    def __init__(self, message: str, firmware: FirmwareVersion | None = None):
        super().__init__(message)
        self.firmware = firmware


@dataclass
class _BandLink:
    """One band's connection state and counters."""

    band: Band
    address: str
    streams_emg: bool
    connected: threading.Event = field(default_factory=threading.Event)
    counts: Counter = field(default_factory=Counter)
    battery_pct: int = -1
    last_error: str = ""
    last_imu_ts_ns: int = 0
    last_emg_ts_ns: int = 0
    last_notification_s: float = 0.0  # time.monotonic() of the newest IMU notification
    emg_samples: int = 0  # EMG samples received on the current connection
    firmware: FirmwareVersion | None = None
    interval_ms: float | None = None  # the connection interval in use, if the radio says
    fatal: str = ""  # why this band cannot be used (too old firmware): connect() fails with it


class MyoDevice(Device):
    """Upper-arm and forearm Myo bands; see the module docstring."""

    name = "myo"
    COUNTERS = Counters(
        fault=["myo_*_malformed_*"],
        link=[
            "myo_*_connect_failures",
            "myo_*_reconnects",
            "myo_*_drops",
            "myo_*_silences",
            "myo_*_bad_quaternion",
        ],
        count=[
            "myo_*_connections",
            "myo_*_imu",
            "myo_*_emg",
            "myo_*_connected",
            "myo_*_battery_pct",
        ],
    )

    def __init__(
        self,
        upper_address: str,
        forearm_address: str,
        radio: Radio | None = None,
        transport_factory: TransportFactory | None = None,
        clock: Callable[[], int] = time.time_ns,
        connect_timeout_s: float = 30.0,
        backoff_initial_s: float = 0.5,
        backoff_max_s: float = 8.0,
        silence_timeout_s: float | None = 3.0,
    ):
        super().__init__()
        if not upper_address or not forearm_address:
            raise ValueError("--source myo needs --upper-address and --forearm-address")
        if upper_address.lower() == forearm_address.lower():
            raise ValueError(
                f"the upper-arm and forearm bands have the same address {upper_address}"
            )
        if not 0 < backoff_initial_s <= backoff_max_s:
            raise ValueError("need 0 < backoff_initial_s <= backoff_max_s")
        self._links = {
            Band.UPPER: _BandLink(Band.UPPER, upper_address, streams_emg=False),
            Band.FOREARM: _BandLink(Band.FOREARM, forearm_address, streams_emg=True),
        }
        self._radio = radio or BleakRadio()
        self._transport_factory = transport_factory or self._radio.transport
        self._clock = clock
        self.connect_timeout_s = connect_timeout_s
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.silence_timeout_s = silence_timeout_s
        self._lock = (
            threading.Lock()
        )  # the pending reading: filled on the event loop, drained by read()
        self._pending = Reading()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._tasks: list[asyncio.Task] = []

    # -- Device -------------------------------------------------------------------------------
    def connect(self) -> None:
        """Connect both bands, one after the other (BlueZ refuses a connect while another is
        being set up), and wait for both; ConnectionError (FirmwareError) if one cannot be used."""
        request_interval = getattr(self._radio, "request_connection_interval", None)
        if request_interval is not None:  # the stack's defaults for new connections (BlueZ)
            request_interval(SHORTEST_INTERVAL_MS, REQUESTED_MAX_INTERVAL_MS)
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="myo-ble", daemon=True)
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._start(), self._loop).result()
        deadline = time.monotonic() + self.connect_timeout_s
        for link in self._links.values():
            while not link.connected.wait(0.05) and not link.fatal and time.monotonic() < deadline:
                pass
            if link.fatal:
                self.disconnect()
                raise FirmwareError(link.fatal)
            if not link.connected.is_set():
                self.disconnect()
                raise ConnectionError(
                    f"{link.band.value} band {link.address}: not "
                    f"connected within {self.connect_timeout_s:g} s"
                    + (f" (last error: {link.last_error})" if link.last_error else "")
                    + "; is it charged, awake (shake it) and in range?"
                )
        self.is_connected = True

    def read(self) -> Reading:
        with self._lock:
            reading, self._pending = self._pending, Reading()
        return reading

    def disconnect(self) -> None:
        if self._loop is None:
            return
        try:
            asyncio.run_coroutine_threadsafe(self._stop(), self._loop).result(
                timeout=2 * CLOSE_TIMEOUT_S
            )
        except Exception:  # a band that does not answer must not keep the service from stopping
            log.warning("the Bluetooth links did not close cleanly", exc_info=True)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=CLOSE_TIMEOUT_S)
        if not self._thread.is_alive():
            self._loop.close()
        self._loop = self._thread = None
        self.is_connected = False

    def counters(self) -> dict[str, int]:
        out = {}
        for link in self._links.values():
            prefix = f"myo_{link.band.value}_"
            out.update({prefix + k: v for k, v in link.counts.items()})
            out[prefix + "connected"] = int(link.connected.is_set())
            out[prefix + "battery_pct"] = link.battery_pct
            if link.interval_ms is not None:
                out[prefix + "interval_us"] = int(round(link.interval_ms * 1e3))
        return out

    def status(self) -> dict[str, dict]:
        """Per band: address, firmware, battery [%], connection interval [ms], connected."""
        return {
            link.band.value: {
                "address": link.address,
                "firmware": str(link.firmware or "?"),
                "battery_pct": link.battery_pct,
                "interval_ms": link.interval_ms,
                "connected": link.connected.is_set(),
            }
            for link in self._links.values()
        }

    # -- connection supervision (event loop thread) -------------------------------------------
    async def _start(self) -> None:
        self._connect_lock = asyncio.Lock()  # one connection set up at a time; FIFO: upper first
        self._tasks = [
            asyncio.create_task(self._keep_connected(link), name=f"myo-{link.band.value}")
            for link in self._links.values()
        ]

    async def _stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def _backoff_s(self, attempt: int) -> float:
        """Wait before attempt ``attempt`` (1 = the first after a drop or failure) [s]."""
        return min(self.backoff_max_s, self.backoff_initial_s * 2 ** (attempt - 1))

    async def _keep_connected(self, link: _BandLink) -> None:
        loop = asyncio.get_running_loop()
        failures = 0  # consecutive failed attempts
        while True:
            lost = asyncio.Event()
            # partial binds this attempt's event: a late callback of an earlier attempt's
            # transport must not mark the current connection lost.
            transport = self._transport_factory(
                link.address, functools.partial(loop.call_soon_threadsafe, lost.set)
            )
            try:
                async with self._connect_lock:
                    await transport.connect()
                    await self._configure(link, transport)
            except asyncio.CancelledError:
                await self._close(transport)
                raise
            except FirmwareError as exc:
                await self._close(transport)
                link.fatal = str(exc)
                log.error("%s", exc)
                return
            except Exception as exc:  # bleak raises BleakError, TimeoutError, OSError, ...
                await self._close(transport)
                failures += 1
                link.counts["connect_failures"] += 1
                link.last_error = f"{type(exc).__name__}: {exc}"
                delay = self._backoff_s(failures)
                log.warning(
                    "%s band %s: connection attempt failed (%s); retrying in %.1f s",
                    link.band.value,
                    link.address,
                    link.last_error,
                    delay,
                )
                await asyncio.sleep(delay)
                continue
            failures = 0
            if link.counts["connections"]:
                link.counts["reconnects"] += 1
                log.info(
                    "%s band %s: reconnected (reconnect #%d)",
                    link.band.value,
                    link.address,
                    link.counts["reconnects"],
                )
            else:
                log.info(
                    "%s band %s: connected, streaming IMU%s",
                    link.band.value,
                    link.address,
                    " and raw EMG" if link.streams_emg else "",
                )
            link.counts["connections"] += 1
            link.last_notification_s = time.monotonic()
            link.emg_samples = 0
            link.connected.set()
            watch = asyncio.create_task(self._watch_emg_rate(link)) if link.streams_emg else None
            try:
                reason = await self._until_lost(link, lost)
            except asyncio.CancelledError:  # the device stops: leave the band to sleep normally
                await self._restore_sleep(link, transport)
                raise
            finally:
                if watch is not None:
                    watch.cancel()
                link.connected.clear()
                await self._close(transport)
            link.counts["drops"] += 1
            delay = self._backoff_s(1)
            log.warning(
                "%s band %s: %s; reconnecting in %.1f s",
                link.band.value,
                link.address,
                reason,
                delay,
            )
            await asyncio.sleep(delay)

    async def _until_lost(self, link: _BandLink, lost: asyncio.Event) -> str:
        """Wait until the link drops or falls silent; returns why."""
        while True:
            if self.silence_timeout_s is None:
                await lost.wait()
                return "connection lost"
            try:
                await asyncio.wait_for(lost.wait(), timeout=self.silence_timeout_s / 4)
                return "connection lost"
            except TimeoutError:
                if time.monotonic() - link.last_notification_s > self.silence_timeout_s:
                    link.counts["silences"] += 1
                    return f"no IMU data for {self.silence_timeout_s:g} s"

    async def _watch_emg_rate(self, link: _BandLink) -> None:
        """Count (and now and then log) every second in which fewer than EMG_LOW_RATE_HZ EMG
        samples arrived: the link is not carrying the band's 200 Hz."""
        last_log = -LOW_RATE_LOG_EVERY_S
        await asyncio.sleep(1.0)  # the first second after subscribing is not representative
        count, t = link.emg_samples, time.monotonic()
        while True:
            await asyncio.sleep(1.0)
            now = time.monotonic()
            rate = (link.emg_samples - count) / (now - t)
            count, t = link.emg_samples, now
            if rate < EMG_LOW_RATE_HZ:
                link.counts["emg_low_rate_seconds"] += 1
                if now - last_log >= LOW_RATE_LOG_EVERY_S:
                    last_log = now
                    interval = f"{link.interval_ms:g} ms" if link.interval_ms else "unknown"
                    log.warning(
                        "%s band %s: EMG at %.0f Hz, below %.0f Hz for a second (connection "
                        "interval %s): shorten the Bluetooth connection interval (docs/devices.md)",
                        link.band.value,
                        link.address,
                        rate,
                        EMG_LOW_RATE_HZ,
                        interval,
                    )

    async def _restore_sleep(self, link: _BandLink, transport: BleTransport) -> None:
        try:
            await asyncio.wait_for(
                transport.write(COMMAND_CHAR, sleep_mode_command(SleepMode.NORMAL)), CLOSE_TIMEOUT_S
            )
            log.info("%s band %s: back to normal sleep", link.band.value, link.address)
        except Exception as exc:  # a band already gone cannot be told
            log.warning(
                "%s band %s: could not restore normal sleep (%s)",
                link.band.value,
                link.address,
                exc,
            )

    async def _configure(self, link: _BandLink, transport: BleTransport) -> None:
        link.firmware = await read_firmware(transport, link.band.value, link.address)
        link.interval_ms = await transport.request_connection_interval(
            SHORTEST_INTERVAL_MS, REQUESTED_MAX_INTERVAL_MS
        )
        if link.interval_ms is not None:
            log.info(
                "%s band %s: connection interval %g ms",
                link.band.value,
                link.address,
                link.interval_ms,
            )
        await transport.write(COMMAND_CHAR, sleep_mode_command())
        await transport.start_notify(IMU_CHAR, lambda payload: self._on_imu(link, payload))
        if link.streams_emg:
            for char in EMG_CHARS:
                await transport.start_notify(char, lambda payload: self._on_emg(link, payload))
        emg_mode = EmgMode.RAW if link.streams_emg else EmgMode.NONE
        await transport.write(COMMAND_CHAR, set_mode_command(emg_mode, ImuMode.DATA))
        try:
            link.battery_pct = decode_battery(await transport.read(BATTERY_CHAR))
            log.info("%s band %s: battery %d %%", link.band.value, link.address, link.battery_pct)
            await transport.start_notify(
                BATTERY_CHAR, lambda payload: self._on_battery(link, payload)
            )
        except Exception as exc:  # informative only
            log.warning(
                "%s band %s: cannot read the battery level (%s)", link.band.value, link.address, exc
            )

    @staticmethod
    def _on_battery(link: _BandLink, payload: bytes) -> None:
        try:
            link.battery_pct = decode_battery(payload)
        except ValueError:
            link.counts["malformed_battery"] += 1

    @staticmethod
    async def _close(transport: BleTransport) -> None:
        try:
            await asyncio.wait_for(transport.disconnect(), timeout=CLOSE_TIMEOUT_S)
        except Exception:
            log.debug("disconnect failed", exc_info=True)

    # -- notifications (event loop thread) ----------------------------------------------------
    def _on_imu(self, link: _BandLink, payload: bytes) -> None:
        ts = max(self._clock(), link.last_imu_ts_ns + 1)
        try:
            imu = decode_imu(payload)
        except ValueError:
            link.counts["malformed_imu"] += 1
            return
        norm = float(np.linalg.norm(imu.quaternion))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            link.counts["bad_quaternion"] += 1
            return
        link.last_imu_ts_ns = ts
        link.last_notification_s = time.monotonic()
        link.counts["imu"] += 1
        sample = BandSample(link.band, ts, imu.quaternion / norm, imu.gyro_dps, imu.accel_g)
        with self._lock:
            self._pending.imu.append(sample)

    def _on_emg(self, link: _BandLink, payload: bytes) -> None:
        ts = max(self._clock(), link.last_emg_ts_ns + 1)
        try:
            samples = decode_emg(payload)
        except ValueError:
            link.counts["malformed_emg"] += 1
            return
        link.last_emg_ts_ns = ts
        link.counts["emg"] += 1
        link.emg_samples += len(samples)
        with self._lock:
            self._pending.emg.append(EmgChunk(ts, samples, EMG_RATE_HZ))


async def read_firmware(transport: BleTransport, band: str, address: str) -> FirmwareVersion:
    """Read and log the band's firmware version; FirmwareError for a pre-1.0 firmware."""
    firmware = decode_firmware(await transport.read(FIRMWARE_CHAR))
    log.info(
        "%s band %s: firmware %s (hardware revision %d)",
        band,
        address,
        firmware,
        firmware.hardware_rev,
    )
    if not firmware.supported:
        raise FirmwareError(
            f"{band} band {address}: firmware {firmware} is older than 1.0 and not supported; "
            "update it with Myo Connect (Thalmic's firmware updater)",
            firmware,
        )
    return firmware
