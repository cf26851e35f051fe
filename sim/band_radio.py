"""The local radio: simulated Myo bands served over loopback TCP in Bluetooth LE's place.

Each TCP connection is a central's scan or GATT connection (``common.radio_link`` has the frames).
What of Bluetooth LE it models, with :class:`RadioParams`:

- **Connection events.** A connected band's notifications wait in its buffer until the next
  connection event, every connection interval, which carries at most ``packets_per_event`` of
  them (what many adapters manage); they are written to the socket together, so they arrive
  bunched, as over the air. A central that asks for nothing gets the stack's default interval
  (BlueZ: 30-50 ms, ``default_interval_ms``); one that asks for [min, max] gets the shortest
  interval in that range the stack allows (``stack_min_interval_ms``; the stack's floor if the
  range lies below it). At 45 ms and 4 packets per event a band can send 89 notifications/s: the
  forearm band's 150 (50 IMU + 100 EMG) do not fit, and EMG falls behind.
- **One connect at a time**, as BlueZ: a connect while another is being set up
  (``connect_s``) is refused with BlueZ's ``org.bluez.Error.InProgress``.
- A connected band stops advertising; :meth:`BandRadio.drop` breaks a band's link (out of range).
"""

from __future__ import annotations

import asyncio
import logging
import math
import threading
from collections import Counter
from dataclasses import dataclass

from common.radio_link import decode_frame, encode_frame, parse_endpoint
from sim.myo_band import SimulatedMyo

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RadioParams:
    """The simulated Bluetooth stack and adapter."""

    default_interval_ms: float = 45.0  # interval without a request (BlueZ's 30-50 ms default) [ms]
    stack_min_interval_ms: float = 7.5  # shortest interval the stack allows (configured BlueZ) [ms]
    packets_per_event: int = 4  # notifications one connection event carries [count]
    connect_s: float = 0.2  # time to set up a connection [s]


class BandRadio:
    """Serves ``bands`` (by address) on ``tcp/HOST:PORT`` from a thread of its own."""

    def __init__(
        self,
        bands: list[SimulatedMyo],
        endpoint: str = "tcp/127.0.0.1:0",
        params: RadioParams = RadioParams(),
    ):
        self.bands = {band.address: band for band in bands}
        self.params = params
        self.counts: Counter = Counter()
        self.intervals_ms: dict[str, float] = {}  # address -> interval of its current connection
        self.connect_log: list[str] = []  # addresses, in the order connections completed
        self._host, self._port = parse_endpoint(endpoint)
        self._connected: dict[str, asyncio.StreamWriter] = {}
        self._connecting = False
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self._loop.run_forever, name="band-radio", daemon=True
        )
        self._server: asyncio.AbstractServer | None = None

    @property
    def endpoint(self) -> str:
        return f"tcp/{self._host}:{self._port}"

    def start(self) -> BandRadio:
        self._thread.start()
        self._server = asyncio.run_coroutine_threadsafe(
            asyncio.start_server(self._serve, self._host, self._port), self._loop
        ).result(5)
        self._port = self._server.sockets[0].getsockname()[1]
        log.info("simulated bands %s on %s", ", ".join(self.bands), self.endpoint)
        return self

    def stop(self) -> None:
        async def close():
            self._server.close()
            for writer in list(self._connected.values()):
                writer.close()

        if self._server is not None:
            asyncio.run_coroutine_threadsafe(close(), self._loop).result(5)
            self._server = None
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)

    def __enter__(self) -> BandRadio:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def drop(self, address: str, reason: str = "connection timeout") -> None:
        """Break a band's link (as if it went out of range); the central sees a disconnect."""

        async def drop():
            writer = self._connected.get(address)
            if writer is not None:
                writer.write(encode_frame({"op": "disconnected", "reason": reason}))
                writer.close()

        asyncio.run_coroutine_threadsafe(drop(), self._loop).result(5)

    def is_connected(self, address: str) -> bool:
        return address in self._connected

    # -- one central's link ----------------------------------------------------------------------
    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        band: SimulatedMyo | None = None
        events: asyncio.Task | None = None
        interval = [self.params.default_interval_ms]
        try:
            while line := await reader.readline():
                try:
                    frame = decode_frame(line)
                    rid, op = frame.get("id"), frame["op"]
                except ValueError as exc:
                    self.counts["malformed_frames"] += 1
                    writer.write(encode_frame({"op": "error", "id": None, "message": str(exc)}))
                    continue
                try:
                    if op == "scan":
                        await asyncio.sleep(
                            min(float(frame.get("timeout_s", 1.0)), 0.5)
                        )  # hears every band at once
                        for b in self.bands.values():
                            if b.address not in self._connected:
                                writer.write(encode_frame(b.advertisement()))
                        answer = {"op": "ok"}
                    elif op == "connect":
                        band = await self._connect(frame.get("address", ""), writer)
                        events = asyncio.create_task(
                            self._connection_events(band, writer, interval)
                        )
                        answer = {"op": "ok"}
                    elif band is None:
                        raise ConnectionError("not connected")
                    elif op == "read":
                        answer = {"op": "value", "data": band.read(frame["char"]).hex()}
                    elif op == "write":
                        band.write(frame["char"], bytes.fromhex(frame["data"]))
                        answer = {"op": "ok"}
                    elif op == "notify":
                        band.subscribe(frame["char"])
                        answer = {"op": "ok"}
                    elif op == "interval":
                        interval[0] = self.grant_interval(
                            float(frame["min_ms"]), float(frame["max_ms"])
                        )
                        self.intervals_ms[band.address] = interval[0]
                        answer = {"op": "interval", "interval_ms": interval[0]}
                    else:
                        raise ValueError(f"unknown op {op!r}")
                except (KeyError, ValueError, ConnectionError) as exc:
                    answer = {"op": "error", "message": str(exc).strip("'\"")}
                writer.write(encode_frame({**answer, "id": rid}))
                await writer.drain()
        except (ConnectionError, OSError):
            pass
        finally:
            if events is not None:
                events.cancel()
            if band is not None and self._connected.get(band.address) is writer:
                del self._connected[band.address]
                band.on_disconnect()
                log.info("band %s disconnected", band.address)
            writer.close()

    def grant_interval(self, min_ms: float, max_ms: float) -> float:
        """The interval the stack gives a request for [min_ms, max_ms] [ms]
        (multiples of 1.25 ms)."""
        floor = max(self.params.stack_min_interval_ms, 7.5)
        granted = max(min_ms, floor) if max(min_ms, floor) <= max_ms else floor
        return math.ceil(granted / 1.25 - 1e-9) * 1.25

    async def _connect(self, address: str, writer: asyncio.StreamWriter) -> SimulatedMyo:
        band = self.bands.get(address)
        if band is None:
            raise ConnectionError(f"device {address} not found")
        if address in self._connected:
            raise ConnectionError(f"{address} is already connected")
        if self._connecting:
            self.counts["refused_in_progress"] += 1
            raise ConnectionError("org.bluez.Error.InProgress: Operation already in progress")
        self._connecting = True
        try:
            await asyncio.sleep(self.params.connect_s)
        finally:
            self._connecting = False
        self._connected[address] = writer
        self.intervals_ms[address] = self.params.default_interval_ms
        self.connect_log.append(address)
        log.info("band %s connected", address)
        return band

    async def _connection_events(
        self, band: SimulatedMyo, writer: asyncio.StreamWriter, interval: list[float]
    ) -> None:
        loop = asyncio.get_running_loop()
        next_event = loop.time()
        while True:
            next_event += interval[0] / 1e3
            await asyncio.sleep(max(0.0, next_event - loop.time()))
            if (
                next_event < loop.time() - 0.1
            ):  # far behind (a stalled host): do not burst to catch up
                next_event = loop.time()
            batch = band.take(self.params.packets_per_event)
            if batch:
                writer.write(
                    b"".join(
                        encode_frame({"op": "notification", "char": c, "data": p.hex()})
                        for c, p in batch
                    )
                )
