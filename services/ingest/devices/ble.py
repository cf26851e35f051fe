"""The radio under the Myo driver: Bluetooth LE through bleak,
or the local radio of simulated bands.

A :class:`Radio` scans and opens :class:`BleTransport` connections (one per band). The driver
(``devices.myo``) and the band tools (``devices.myo_tools``) are the same code over either:

- :class:`BleakRadio`: real bands (BlueZ on Linux, CoreBluetooth on macOS, WinRT on Windows).
- :class:`LocalRadio`: ``tcp/HOST:PORT``, simulated bands served by ``python -m sim --bands-listen``
  (``common.radio_link`` has the wire format).

Connection interval. The forearm band sends ~150 notifications/s (50 IMU + 100 EMG); at BlueZ's
default 30-50 ms interval an adapter carries a few notifications per connection event and EMG
falls behind. A central cannot pick the interval through bleak (it has no API for it); on Linux
the kernel's defaults for new connections are
``/sys/kernel/debug/bluetooth/hci<N>/conn_min_interval`` and ``conn_max_interval`` (units of
1.25 ms; 24 and 40 by default). :meth:`BleakRadio.request_connection_interval` writes
them when it may (root) and otherwise says in the log what to set (docs/devices.md).
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from common.radio_link import decode_frame, encode_frame, parse_endpoint

log = logging.getLogger(__name__)

#: The shortest connection interval Bluetooth LE allows [ms] (6 x 1.25 ms), and the longest one
#: the driver asks for: 150 notifications/s need about one event per 7 ms at 1 packet per event.
SHORTEST_INTERVAL_MS = 7.5
REQUESTED_MAX_INTERVAL_MS = 15.0
#: BlueZ's (Linux kernel's) connection-interval defaults, in 1.25 ms units, and where they live.
BLUEZ_DEBUGFS = Path("/sys/kernel/debug/bluetooth")


@dataclass(frozen=True)
class Advertisement:
    """One device seen while scanning."""

    name: str
    address: str  # a MAC on Linux and Windows, a CoreBluetooth UUID on macOS
    rssi: int  # [dBm]
    service_uuids: tuple[str, ...]


class BleTransport(Protocol):
    """One Bluetooth LE connection to one band. Coroutines, run on the caller's event loop."""

    async def connect(self) -> None: ...

    async def disconnect(self) -> None: ...

    async def write(self, char_uuid: str, data: bytes) -> None: ...

    async def read(self, char_uuid: str) -> bytes: ...

    async def start_notify(self, char_uuid: str, callback: Callable[[bytes], None]) -> None: ...

    async def request_connection_interval(self, min_ms: float, max_ms: float) -> float | None:
        """Ask for a connection interval in [min_ms, max_ms]; the interval in use [ms] if known."""
        ...


#: ``(address, on_disconnect) -> transport``; ``on_disconnect()`` may be called from any thread.
TransportFactory = Callable[[str, Callable[[], None]], BleTransport]


class Radio(Protocol):
    def transport(self, address: str, on_disconnect: Callable[[], None]) -> BleTransport: ...

    async def scan(self, timeout_s: float) -> list[Advertisement]: ...


# -- bleak ---------------------------------------------------------------------------------------
class BleakTransport:
    """:class:`BleTransport` over ``bleak.BleakClient``."""

    def __init__(self, address: str, on_disconnect: Callable[[], None], timeout_s: float = 20.0):
        from bleak import BleakClient

        self._client = BleakClient(
            address, disconnected_callback=lambda _client: on_disconnect(), timeout=timeout_s
        )

    async def connect(self) -> None:
        await self._client.connect()

    async def disconnect(self) -> None:
        await self._client.disconnect()

    async def write(self, char_uuid: str, data: bytes) -> None:
        await self._client.write_gatt_char(char_uuid, data, response=True)

    async def read(self, char_uuid: str) -> bytes:
        return bytes(await self._client.read_gatt_char(char_uuid))

    async def start_notify(self, char_uuid: str, callback: Callable[[bytes], None]) -> None:
        await self._client.start_notify(char_uuid, lambda _char, data: callback(bytes(data)))

    async def request_connection_interval(self, min_ms: float, max_ms: float) -> float | None:
        # set before connecting (BleakRadio.request_connection_interval); bleak cannot query it
        return None


def bluez_interval_settings(
    min_ms: float, max_ms: float, debugfs: Path = BLUEZ_DEBUGFS
) -> list[str]:
    """Set the kernel's connection-interval defaults for new LE connections on every adapter
    where permitted; returns one line per adapter saying what was done or what to do by hand."""
    units = (math.ceil(min_ms / 1.25), math.floor(max_ms / 1.25))
    lines = []
    try:
        adapters = sorted(debugfs.glob("hci*"))
    except PermissionError:
        adapters = []
    if not adapters:
        return [
            f"cannot see {debugfs}/hci*/conn_min_interval (debugfs not mounted, or not root): "
            f"to stream EMG at 200 Hz set conn_min_interval to {units[0]} and conn_max_interval "
            f"to {units[1]} there as root, or MinConnectionInterval={units[0]} and "
            f"MaxConnectionInterval={units[1]} in the [LE] section of /etc/bluetooth/main.conf "
            "(BlueZ >= 5.55, then restart bluetoothd); see docs/devices.md"
        ]
    for adapter in adapters:
        try:  # max first: the kernel refuses a min above the current max
            (adapter / "conn_max_interval").write_text(str(units[1]))
            (adapter / "conn_min_interval").write_text(str(units[0]))
            lines.append(
                f"{adapter.name}: connection interval "
                f"{units[0] * 1.25:g}-{units[1] * 1.25:g} ms for new connections"
            )
        except OSError as exc:
            lines.append(
                f"{adapter.name}: cannot set {adapter}/conn_min_interval, conn_max_interval "
                f"({exc}); as root: echo {units[1]} > {adapter}/conn_max_interval; echo "
                f"{units[0]} > {adapter}/conn_min_interval"
            )
    return lines


class BleakRadio:
    """Real Bluetooth LE through bleak."""

    def transport(self, address: str, on_disconnect: Callable[[], None]) -> BleTransport:
        return BleakTransport(address, on_disconnect)

    async def scan(self, timeout_s: float) -> list[Advertisement]:
        from bleak import BleakScanner

        found = await BleakScanner.discover(timeout=timeout_s, return_adv=True)
        return [
            Advertisement(
                adv.local_name or device.name or "",
                device.address,
                int(adv.rssi),
                tuple(u.lower() for u in adv.service_uuids),
            )
            for device, adv in found.values()
        ]

    @staticmethod
    def request_connection_interval(min_ms: float, max_ms: float) -> None:
        for line in bluez_interval_settings(min_ms, max_ms):
            log.warning(line) if "cannot" in line else log.info(line)


# -- the local radio (simulated bands) ------------------------------------------------------------
class LinkError(ConnectionError):
    """The local radio refused a request or the link broke."""


class LocalTransport:
    """:class:`BleTransport` over the local radio (``common.radio_link``)."""

    def __init__(self, host: str, port: int, address: str, on_disconnect: Callable[[], None]):
        self._host, self._port, self.address = host, port, address
        self._on_disconnect = on_disconnect
        self._ids = itertools.count(1)
        self._pending: dict[int, asyncio.Future] = {}
        self._callbacks: dict[str, Callable[[bytes], None]] = {}
        self._writer: asyncio.StreamWriter | None = None
        self._reader_task: asyncio.Task | None = None
        self._closing = False
        self.advertisements: list[dict] = []  # what a scan link heard

    async def open(self) -> None:
        try:
            reader, self._writer = await asyncio.open_connection(self._host, self._port)
        except OSError as exc:
            raise LinkError(
                f"no local radio at tcp/{self._host}:{self._port} "
                f"({exc}): is `python -m sim --bands-listen` running?"
            ) from exc
        self._reader_task = asyncio.create_task(self._read_loop(reader))

    async def request(self, op: str, **fields) -> dict:
        if self._writer is None:
            raise LinkError("not connected")
        rid = next(self._ids)
        future = asyncio.get_running_loop().create_future()
        self._pending[rid] = future
        self._writer.write(encode_frame({"op": op, "id": rid, **fields}))
        await self._writer.drain()
        answer = await future
        if answer["op"] == "error":
            raise LinkError(
                f"{op} {fields.get('char', self.address)}: {answer.get('message', 'refused')}"
            )
        return answer

    async def _read_loop(self, reader: asyncio.StreamReader) -> None:
        reason = "link closed"
        try:
            while line := await reader.readline():
                try:
                    frame = decode_frame(line)
                except ValueError:
                    log.warning("local radio: malformed frame dropped")
                    continue
                op = frame["op"]
                if op == "notification":
                    callback = self._callbacks.get(frame.get("char"))
                    if callback is not None:
                        callback(bytes.fromhex(frame.get("data", "")))
                elif op == "disconnected":
                    reason = frame.get("reason", "disconnected")
                    break
                elif op == "adv":
                    self.advertisements.append(frame)
                elif (
                    future := self._pending.pop(frame.get("id"), None)
                ) is not None and not future.done():
                    future.set_result(frame)
        except (OSError, asyncio.IncompleteReadError) as exc:
            reason = str(exc)
        finally:
            for future in self._pending.values():
                if not future.done():
                    future.set_exception(LinkError(reason))
            self._pending.clear()
            if not self._closing:
                self._on_disconnect()

    async def connect(self) -> None:
        await self.open()
        await self.request("connect", address=self.address)

    async def disconnect(self) -> None:
        self._closing = True
        if self._writer is not None:
            self._writer.close()
            try:
                await self._writer.wait_closed()
            except OSError:
                pass
        if self._reader_task is not None:
            await asyncio.gather(self._reader_task, return_exceptions=True)

    async def write(self, char_uuid: str, data: bytes) -> None:
        await self.request("write", char=char_uuid, data=bytes(data).hex())

    async def read(self, char_uuid: str) -> bytes:
        return bytes.fromhex((await self.request("read", char=char_uuid))["data"])

    async def start_notify(self, char_uuid: str, callback: Callable[[bytes], None]) -> None:
        self._callbacks[char_uuid] = callback
        await self.request("notify", char=char_uuid)

    async def request_connection_interval(self, min_ms: float, max_ms: float) -> float | None:
        return float((await self.request("interval", min_ms=min_ms, max_ms=max_ms))["interval_ms"])


class LocalRadio:
    """Simulated bands at ``tcp/HOST:PORT``."""

    def __init__(self, endpoint: str):
        self.endpoint = endpoint
        self._host, self._port = parse_endpoint(endpoint)

    def transport(self, address: str, on_disconnect: Callable[[], None]) -> BleTransport:
        return LocalTransport(self._host, self._port, address, on_disconnect)

    async def scan(self, timeout_s: float) -> list[Advertisement]:
        link = LocalTransport(self._host, self._port, "", lambda: None)
        await link.open()
        try:
            await link.request("scan", timeout_s=timeout_s)
        finally:
            await link.disconnect()
        return [
            Advertisement(
                a.get("name", ""),
                a["address"],
                int(a.get("rssi", 0)),
                tuple(a.get("service_uuids", ())),
            )
            for a in link.advertisements
        ]

    @staticmethod
    def request_connection_interval(min_ms: float, max_ms: float) -> None:
        """Per connection, through each transport."""


def make_radio(spec: str) -> Radio:
    """``bleak`` (Bluetooth LE) or ``tcp/HOST:PORT`` (simulated bands); ValueError otherwise."""
    if spec == "bleak":
        return BleakRadio()
    if spec.startswith("tcp/"):
        return LocalRadio(spec)
    raise ValueError(
        f"unknown radio {spec!r}: bleak (Bluetooth LE) or "
        "tcp/HOST:PORT (simulated bands: python -m sim --bands-listen)"
    )
