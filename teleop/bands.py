"""``teleop bands``: find the Myo bands, tell them apart, save which is which.

scan
    Lists the Myos in range (the control service d5060001-... in their advertisement) with name,
    address, RSSI, battery and firmware; a band with pre-1.0 firmware is listed as refused.
identify
    Vibrates a band and sets its LEDs (upper arm blue, forearm green).
assign
    Asks the user to shake the band on the upper arm, sees which band moved, and saves the pair
    (``~/.config/armband-teleop/bands.json``), so the ingest and ``teleop up --device myo`` need
    no addresses.

``--radio`` (every command): ``bleak`` (Bluetooth LE, the default) or ``tcp/HOST:PORT`` for
simulated bands (``python -m sim --bands-listen tcp/HOST:PORT``).
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from services.ingest import (
    BAND_COLOURS,
    FirmwareError,
    assignment,
    decide_upper,
    make_radio,
    rotation_rates,
    scan_myos,
)
from services.ingest import identify as identify_band
from teleop.arm_side import resolve_arm

bands_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=None,
    help="Find the Myo bands, tell them apart, save which is which.",
)
err = Console(stderr=True)

RadioOpt = Annotated[
    str,
    typer.Option(
        help="bleak (Bluetooth LE) or tcp/HOST:PORT "
        "(simulated bands: python -m sim --bands-listen)."
    ),
]
BandsFileOpt = Annotated[
    Path | None,
    typer.Option(
        "--bands", help="Band assignment file (default ~/.config/armband-teleop/bands.json)."
    ),
]


def _radio(spec: str):
    try:
        return make_radio(spec)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--radio") from exc


def _run(coroutine, what: str):
    """Run a band coroutine; a radio that is not there (no adapter, no simulator) is a clear error,
    exit 1."""
    try:
        return asyncio.run(coroutine)
    except FirmwareError as exc:
        err.print(f"[red]{exc}[/red]")
        raise typer.Exit(1) from None
    except Exception as exc:  # bleak: BleakError / FileNotFoundError (no BlueZ), OSError, ...
        err.print(
            f"[red]cannot {what}: {type(exc).__name__}: {exc}[/red] (is a Bluetooth "
            "adapter present and on, or the simulated bands' radio running?)"
        )
        raise typer.Exit(1) from None


@bands_app.command()
def scan(
    radio: RadioOpt = "bleak",
    timeout: Annotated[float, typer.Option(help="Scan for this many seconds.")] = 5.0,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
) -> None:
    """List the Myo bands in range: name, address, RSSI, battery, firmware."""
    found = _run(scan_myos(_radio(radio), timeout), "scan")
    if json_out:
        import json

        print(
            json.dumps(
                [
                    {
                        "name": b.name,
                        "address": b.address,
                        "rssi_dbm": b.rssi,
                        "battery_pct": b.battery_pct,
                        "firmware": str(b.firmware) if b.firmware else None,
                        "error": b.error,
                    }
                    for b in found
                ],
                indent=2,
            )
        )
        return
    table = Table(title=f"Myo bands in range ({radio})")
    for column in ("name", "address", "RSSI [dBm]", "battery [%]", "firmware", "note"):
        table.add_column(column)
    for b in found:
        table.add_row(
            b.name,
            b.address,
            str(b.rssi),
            "" if b.battery_pct is None else str(b.battery_pct),
            str(b.firmware or ""),
            b.error,
        )
    Console().print(table)
    if not found:
        err.print("no Myo found: is it awake (shake it) and not connected to another host?")
        raise typer.Exit(1)


@bands_app.command()
def identify(
    upper: Annotated[
        str | None,
        typer.Option(help="Address of the band to vibrate as the upper-arm band (LED blue)."),
    ] = None,
    forearm: Annotated[
        str | None,
        typer.Option(help="Address of the band to vibrate as the forearm band (LED green)."),
    ] = None,
    radio: RadioOpt = "bleak",
) -> None:
    """Vibrate a band and set its LEDs to its role's colour."""
    if not (upper or forearm):
        raise typer.BadParameter("give --upper ADDR and/or --forearm ADDR")
    r = _radio(radio)
    for band, address in (("upper", upper), ("forearm", forearm)):
        if address:
            firmware = _run(identify_band(r, address, band), f"identify {address}")
            err.print(f"{band} band {address} (firmware {firmware}) vibrates; LEDs {_colour(band)}")


def _colour(band: str) -> str:
    return {(0, 0, 255): "blue", (0, 255, 0): "green"}.get(
        BAND_COLOURS[band][0], str(BAND_COLOURS[band][0])
    )


@bands_app.command()
def assign(
    radio: RadioOpt = "bleak",
    addresses: Annotated[
        str | None,
        typer.Option(
            help="The two bands' addresses, comma-separated (default: the two Myos a scan finds)."
        ),
    ] = None,
    watch: Annotated[
        float, typer.Option(help="Seconds to watch the bands while the user shakes one.")
    ] = 6.0,
    arm: Annotated[
        str,
        typer.Option(
            help="The arm the bands are worn on: right or left (saved: calibrate and up use it)."
        ),
    ] = "right",
    out: BandsFileOpt = None,
) -> None:
    """Shake the band on your upper arm: the one that moves is the upper-arm band; save the pair."""
    arm = resolve_arm(arm)  # checks it
    r = _radio(radio)
    if addresses:
        pair = [a.strip() for a in addresses.split(",") if a.strip()]
    else:
        found = [b for b in _run(scan_myos(r, 3.0), "scan") if not b.error]
        pair = [b.address for b in found]
        err.print(f"found {len(pair)} usable Myo band(s): {', '.join(pair) or 'none'}")
    if len(pair) != 2:
        err.print("[red]need exactly two bands[/red] (--addresses A,B to choose)")
        raise typer.Exit(1)
    err.print(
        f"[bold]Shake the band on your {arm} upper arm now[/bold], "
        f"keep the forearm still (watching {watch:g} s)"
    )
    rates = _run(rotation_rates(r, pair, watch), "watch the bands")
    try:
        upper = decide_upper(rates)
    except ValueError as exc:
        err.print(f"[red]{exc}[/red]; run it again")
        raise typer.Exit(1) from None
    forearm = next(a for a in pair if a != upper)
    err.print(
        f"upper arm: {upper} ({rates[upper]:.0f} deg/s); "
        f"forearm: {forearm} ({rates[forearm]:.0f} deg/s)"
    )
    path = assignment.save(
        assignment.BandAssignment(
            upper_address=upper, forearm_address=forearm, arm=arm, radio=radio
        ),
        out,
    )
    _run(
        identify_band(r, upper, "upper"), f"identify {upper}"
    )  # the user sees it: blue on the upper arm
    err.print(
        f"saved {path}; the upper-arm band now shows blue. "
        "Next: teleop calibrate, then teleop up --device myo"
    )
