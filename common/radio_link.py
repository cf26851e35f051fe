"""The local radio's wire format: a loopback TCP link that takes Bluetooth LE's place.

The simulated bands (``sim.band_radio``) serve it; the ingest's Myo driver reaches them through
``services.ingest.devices.ble.LocalRadio``, the same driver code as over bleak. One TCP connection
is one BLE central's view: either a scan, or one GATT connection to one band.

Frames are JSON objects, one per line (UTF-8, ``\\n``-terminated); bytes travel as hex strings.
Requests carry an ``id`` that the answer repeats.

    central -> radio                               radio -> central
    {"op": "scan", "id": 1, "timeout_s": 2}        {"op": "adv", "name", "address", "rssi",
                                                    "service_uuids"} ...
                                                   {"op": "ok", "id": 1}
    {"op": "connect", "id", "address"}             {"op": "ok", "id"} | {"op": "error", "id",
                                                    "message"}
    {"op": "read", "id", "char"}                   {"op": "value", "id", "data": "hex"}
    {"op": "write", "id", "char", "data": "hex"}   {"op": "ok", "id"}
    {"op": "notify", "id", "char"}                 {"op": "ok", "id"}
    {"op": "interval", "id", "min_ms", "max_ms"}   {"op": "interval", "id", "interval_ms": granted}
    (unsolicited, any time)                        {"op": "notification", "char", "data": "hex"}
    (unsolicited, then EOF)                        {"op": "disconnected", "reason"}

A connection event's notifications are written together, so they arrive together, as over the air.
"""

from __future__ import annotations

import json

#: Longest frame accepted [bytes] (a notification is ~120).
MAX_FRAME_BYTES = 4096
REQUESTS = ("scan", "connect", "read", "write", "notify", "interval")


def encode_frame(message: dict) -> bytes:
    return json.dumps(message, separators=(",", ":")).encode() + b"\n"


def decode_frame(line: bytes) -> dict:
    """One frame; ValueError (with what was wrong) for
    anything that is not a JSON object with an ``op``."""
    if len(line) > MAX_FRAME_BYTES:
        raise ValueError(f"frame of {len(line)} bytes exceeds {MAX_FRAME_BYTES}")
    try:
        message = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"not a JSON frame: {exc}") from exc
    if not isinstance(message, dict) or not isinstance(message.get("op"), str):
        raise ValueError("a frame is a JSON object with a string 'op'")
    return message


def parse_endpoint(endpoint: str) -> tuple[str, int]:
    """``tcp/HOST:PORT`` (the zenoh-like spelling the CLI uses) -> (host, port)."""
    if not endpoint.startswith("tcp/") or ":" not in endpoint:
        raise ValueError(f"a local radio endpoint is tcp/HOST:PORT, got {endpoint!r}")
    host, _, port = endpoint[4:].rpartition(":")
    if not port.isdigit() or not 0 <= int(port) < 65536:  # 0: any free port (a server)
        raise ValueError(f"bad port in {endpoint!r}")
    return host, int(port)
