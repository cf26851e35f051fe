"""Ingest service: real input devices
(Myo bands over Bluetooth LE, LSL inlets, recordings) onto the bus.

Public API (what tools use): the LSL stream layout, shared with ``teleop lsl-outlet``; the radios,
the band tools and the band assignment, for ``teleop bands``.
"""

from services.ingest.clutch import ClutchParams, EmgClutch
from services.ingest.devices import assignment
from services.ingest.devices.ble import make_radio
from services.ingest.devices.lsl import DEFAULT_PREFIX, LslOutlets, stream_name
from services.ingest.devices.myo import FirmwareError
from services.ingest.devices.myo_tools import (
    BAND_COLOURS,
    BandInfo,
    decide_upper,
    identify,
    rotation_rates,
    scan_myos,
)

__all__ = [
    "BAND_COLOURS",
    "BandInfo",
    "ClutchParams",
    "EmgClutch",
    "DEFAULT_PREFIX",
    "FirmwareError",
    "LslOutlets",
    "assignment",
    "decide_upper",
    "identify",
    "make_radio",
    "rotation_rates",
    "scan_myos",
    "stream_name",
]
