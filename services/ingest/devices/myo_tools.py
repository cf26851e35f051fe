"""Finding and telling apart Myo bands: scan, identify (vibrate + LED), watch which one moves.

The same GATT code as the driver (``devices.myo``), over any radio (``devices.ble``): bleak for real
bands, the local radio for ``sim``'s. Coroutines; ``teleop bands`` runs them with ``asyncio.run``.
Every connection reads (and logs) the firmware version and refuses a pre-1.0 firmware, and leaves
the band in normal sleep.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from dataclasses import dataclass

import numpy as np

from common.myo_protocol import (
    BATTERY_CHAR,
    COMMAND_CHAR,
    CONTROL_SERVICE,
    IMU_CHAR,
    EmgMode,
    FirmwareVersion,
    ImuMode,
    SleepMode,
    Vibration,
    decode_battery,
    decode_imu,
    leds_command,
    set_mode_command,
    sleep_mode_command,
    vibrate_command,
)
from services.ingest.devices.ble import Advertisement, BleTransport, Radio
from services.ingest.devices.myo import read_firmware

log = logging.getLogger(__name__)

#: LED colours (logo, bar) that ``identify`` sets per band: upper blue, forearm green.
BAND_COLOURS = {"upper": ((0, 0, 255), (0, 0, 255)), "forearm": ((0, 255, 0), (0, 255, 0))}
#: ``decide_upper``: the shaken band's mean rotation rate must be this many times the other's,
#: and above MIN_SHAKE_DPS [deg/s].
SHAKE_RATIO = 3.0
MIN_SHAKE_DPS = 20.0


@dataclass(frozen=True)
class BandInfo:
    """A Myo found by a scan."""

    name: str
    address: str
    rssi: int  # [dBm]
    battery_pct: int | None = None
    firmware: FirmwareVersion | None = None
    error: str = ""  # why battery / firmware could not be read (or the firmware is refused)


def is_myo(adv: Advertisement) -> bool:
    return CONTROL_SERVICE in (u.lower() for u in adv.service_uuids)


@contextlib.asynccontextmanager
async def connected(radio: Radio, address: str, band: str = "band"):
    """One GATT connection with the firmware checked; yields (transport, firmware); on leaving
    puts the band back to normal sleep and disconnects."""
    lost = asyncio.Event()
    loop = asyncio.get_running_loop()
    transport: BleTransport = radio.transport(address, lambda: loop.call_soon_threadsafe(lost.set))
    await transport.connect()
    try:
        firmware = await read_firmware(transport, band, address)
        yield transport, firmware
    finally:
        with contextlib.suppress(Exception):
            await transport.write(COMMAND_CHAR, sleep_mode_command(SleepMode.NORMAL))
        with contextlib.suppress(Exception):
            await transport.disconnect()


async def scan_myos(radio: Radio, timeout_s: float = 5.0) -> list[BandInfo]:
    """Myos in range, strongest first, each with its battery and firmware
    (read one band at a time)."""
    found = sorted((a for a in await radio.scan(timeout_s) if is_myo(a)), key=lambda a: -a.rssi)
    out = []
    for adv in found:
        try:
            async with connected(radio, adv.address) as (transport, firmware):
                battery = decode_battery(await transport.read(BATTERY_CHAR))
            out.append(BandInfo(adv.name, adv.address, adv.rssi, battery, firmware))
        except Exception as exc:  # a band that will not answer is still listed
            firmware = getattr(exc, "firmware", None)
            out.append(
                BandInfo(
                    adv.name, adv.address, adv.rssi, None, firmware, f"{type(exc).__name__}: {exc}"
                )
            )
    return out


async def identify(radio: Radio, address: str, band: str) -> FirmwareVersion:
    """Vibrate the band and set its LEDs to its role's colour (``BAND_COLOURS``)."""
    async with connected(radio, address, band) as (transport, firmware):
        logo, bar = BAND_COLOURS[band]
        await transport.write(COMMAND_CHAR, leds_command(logo, bar))
        await transport.write(COMMAND_CHAR, vibrate_command(Vibration.MEDIUM))
    return firmware


async def rotation_rates(radio: Radio, addresses: list[str], seconds: float) -> dict[str, float]:
    """Each band's mean rotation rate |gyro| [deg/s] over ``seconds`` of IMU data, all bands
    streaming at once (connected one after the other)."""
    rates: dict[str, list[float]] = {a: [] for a in addresses}
    async with contextlib.AsyncExitStack() as stack:
        for address in addresses:
            transport, _ = await stack.enter_async_context(connected(radio, address))
            await transport.write(COMMAND_CHAR, sleep_mode_command(SleepMode.NEVER_SLEEP))

            def on_imu(payload: bytes, a=address) -> None:
                try:
                    rates[a].append(float(np.linalg.norm(decode_imu(payload).gyro_dps)))
                except ValueError:
                    pass

            await transport.start_notify(IMU_CHAR, on_imu)
            await transport.write(COMMAND_CHAR, set_mode_command(EmgMode.NONE, ImuMode.DATA))
        await asyncio.sleep(seconds)
    return {a: float(np.mean(r)) if r else 0.0 for a, r in rates.items()}


def decide_upper(rates_dps: dict[str, float]) -> str:
    """The address of the shaken band; ValueError when it is not clear which one moved."""
    if len(rates_dps) != 2:
        raise ValueError(f"need exactly two bands, got {len(rates_dps)}")
    (a, ra), (b, rb) = sorted(rates_dps.items(), key=lambda kv: -kv[1])
    if ra < MIN_SHAKE_DPS:
        raise ValueError(
            f"neither band moved (mean rotation rate {ra:.0f} and {rb:.0f} deg/s): shake it harder"
        )
    if ra < SHAKE_RATIO * rb:
        raise ValueError(
            f"both bands moved ({a}: {ra:.0f} deg/s, {b}: "
            f"{rb:.0f} deg/s): shake only the upper-arm band"
        )
    return a
