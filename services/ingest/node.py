"""Zenoh adapter of the ingest service: real input devices
(Myo bands, LSL inlets, recordings) onto the bus.

The streaming loop is ``common.device_node``; the simulated operator and devices are ``sim``'s
(``python -m sim``, a process of its own that takes the ingest's place on the bus).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
import zenoh

from common.cli import DEFAULT, SessionOpt
from common.csv_table import CsvFormatError
from common.device import Device
from common.device_node import DurationOpt, WaitForOpt, run_device
from common.params import load_params, param_help
from common.zenoh_args import zenoh_command
from services.ingest.devices import assignment
from services.ingest.devices.ble import make_radio
from services.ingest.devices.combined import CombinedDevice
from services.ingest.devices.csv_replay import CsvReplay
from services.ingest.devices.emg_csv import EmgCsvReplay
from services.ingest.devices.gesture_clutch import GestureClutch
from services.ingest.devices.lsl import DEFAULT_PREFIX, LslInlet
from services.ingest.devices.myo import MyoDevice
from services.ingest.params import SOURCES, IngestParams

VIRTUAL_MOVED = (
    "the virtual operator is a process of its own: python -m sim (teleop sim), same options"
)
CLUTCHES = ("double-squeeze",)


def make_device(
    source: str,
    imu: Path | None = None,
    emg_csv: Path | None = None,
    upper_address: str | None = None,
    forearm_address: str | None = None,
    lsl_prefix: str = DEFAULT_PREFIX,
    radio: str | None = None,
    bands: Path | None = None,
) -> Device:
    """The device the options ask for; ValueError
    (with a clear message) for bad options or files."""
    if source == "csv":
        if imu is None and emg_csv is None:
            raise ValueError(
                "--source csv needs --imu FILE.csv and/or --emg-csv SESSION_DIR_OR_FILE"
            )
        replays = ([CsvReplay(imu)] if imu is not None else []) + (
            [EmgCsvReplay(emg_csv)] if emg_csv is not None else []
        )
        return replays[0] if len(replays) == 1 else CombinedDevice(replays)
    if source == "myo":
        if not (upper_address and forearm_address):  # the user's saved assignment
            saved = assignment.load(bands)
            upper_address, forearm_address = (
                upper_address or saved.upper_address,
                forearm_address or saved.forearm_address,
            )
            radio = radio or saved.radio
        return MyoDevice(upper_address, forearm_address, radio=make_radio(radio or "bleak"))
    if source == "lsl":
        return LslInlet(lsl_prefix)
    if source == "virtual":
        raise ValueError(VIRTUAL_MOVED)
    raise ValueError(f"unknown source {source!r}; choose from {', '.join(SOURCES)}")


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="JSON or YAML file overriding IngestParams fields (teleop params ingest).",
        ),
    ] = None,
    source: Annotated[str | None, typer.Option(help=param_help(IngestParams, "source"))] = None,
    imu: Annotated[
        Path | None,
        typer.Option(
            help="Band quaternions CSV t_s,qu_w..qu_z,qf_w..qf_z to replay (--source csv)."
        ),
    ] = None,
    emg_csv: Annotated[
        Path | None,
        typer.Option(
            help="Recorded EMG to replay (--source csv): a myo-readings session "
            "folder (0.txt, 7.txt) or one file of e1..e8,label lines at 200 Hz."
        ),
    ] = None,
    upper_address: Annotated[
        str | None, typer.Option(help=param_help(IngestParams, "upper_address"))
    ] = None,
    forearm_address: Annotated[
        str | None, typer.Option(help=param_help(IngestParams, "forearm_address"))
    ] = None,
    lsl_prefix: Annotated[
        str | None, typer.Option(help=param_help(IngestParams, "lsl_prefix"))
    ] = None,
    radio: Annotated[
        str | None,
        typer.Option(
            help="How to reach the bands (--source myo): bleak (Bluetooth "
            "LE) or tcp/HOST:PORT (simulated bands: python -m sim "
            "--bands-listen); default: the saved assignment's, else bleak."
        ),
    ] = None,
    bands: Annotated[
        Path | None,
        typer.Option(help="Band assignment file (default ~/.config/armband-teleop/bands.json)."),
    ] = None,
    clutch: Annotated[
        str | None,
        typer.Option(
            help="Hands-free clutch from the EMG: double-squeeze (two short "
            "squeezes, onsets within 0.6 s, toggle engage / disengage)."
        ),
    ] = None,
    duration: DurationOpt = None,
    wait_for: WaitForOpt = None,
) -> None:
    """Ingest: Myo bands, LSL streams or a replayed recording: band IMU and EMG."""
    if source == "virtual":  # says where it went, where the model would only say "not one of"
        raise typer.BadParameter(VIRTUAL_MOVED, param_hint="--source")
    p = load_params(
        IngestParams,
        params,
        source=source,
        upper_address=upper_address,
        forearm_address=forearm_address,
        lsl_prefix=lsl_prefix,
    )
    try:
        device = make_device(
            p.source, imu, emg_csv, p.upper_address, p.forearm_address, p.lsl_prefix, radio, bands
        )
        if clutch is not None:
            if clutch not in CLUTCHES:
                raise ValueError(f"unknown clutch {clutch!r}; choose from {', '.join(CLUTCHES)}")
            device = GestureClutch(device)
    except (ValueError, CsvFormatError) as exc:
        raise typer.BadParameter(str(exc)) from exc
    run_device(zconf, session, device, duration, wait_for)
