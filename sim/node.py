"""``python -m sim``: the virtual operator
(or a task operator, armbands or haptic stylus) in real time on the bus.

Streams the simulated device through ``common.device_node`` as the ingest would stream real bands
(see the package docstring for why in the ingest's place, and what remains).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
import zenoh

from common.arm_model import ARM_SIDES, DEFAULT_FOREARM_M, DEFAULT_UPPER_ARM_M, ArmModel, ArmSide
from common.cli import DEFAULT, SessionOpt
from common.csv_table import CsvFormatError
from common.device import Device
from common.device_node import DurationOpt, WaitForOpt, run_device
from common.zenoh_args import zenoh_command
from sim.band_radio import RadioParams
from sim.bands import BandsParams, SimulatedBands
from sim.calibration_poses import CalibrationPoseScript
from sim.paths import SHAPES
from sim.profile import PROFILES, SensorProfile, resolve_profile
from sim.task_operator import INTERFACES, TASKS, task_device
from sim.virtual import VirtualOperator, make_script


def make_device(
    shape: str,
    path: Path | None,
    profile: str | SensorProfile,
    seed: int,
    arm: ArmModel,
    task: str | None = None,
    interface: str = "armband",
    scale: float | None = None,
    bands_listen: str | None = None,
    bands: BandsParams = BandsParams(),
    radio: RadioParams = RadioParams(),
    arm_side: ArmSide = "right",
) -> Device:
    """The simulated device the options ask for; ValueError
    (with a clear message) for bad options or files.

    With ``bands_listen`` the operator wears simulated Myo bands served on that endpoint
    (``sim.bands``) instead of handing its samples to the bus. ``arm_side``: the arm the person
    wears the bands on (``sim.laterality``)."""
    profile = resolve_profile(profile)
    if task is not None:
        if bands_listen:
            raise ValueError("--bands-listen plays a shape or the calibration poses, not a --task")
        return task_device(task, interface, arm, profile, seed, scale, arm_side)
    if shape == "calibration":
        script = CalibrationPoseScript(arm)
    elif shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; choose from {', '.join(SHAPES)} or calibration")
    else:
        script = make_script(arm, shape, path)
    if bands_listen:
        return SimulatedBands(script, profile, seed, bands_listen, bands, radio, arm_side)
    return VirtualOperator(script, profile, seed, arm_side=arm_side)


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    shape: Annotated[
        str,
        typer.Option(
            help=f"Shape the virtual operator traces: {', '.join(SHAPES)}; or "
            "calibration (arm hanging, then forward: for teleop calibrate)."
        ),
    ] = "square",
    path: Annotated[
        Path | None,
        typer.Option(
            help="Wrist path CSV t_s,x_m,y_m,z_m (displacement from the start) instead of a shape."
        ),
    ] = None,
    profile: Annotated[
        str, typer.Option(help=f"Sensor model of the virtual operator: {', '.join(PROFILES)}.")
    ] = "paper",
    sensor_profile: Annotated[
        Path | None,
        typer.Option(
            help="Sensor profile file (YAML or JSON of sim.profile.SensorProfile "
            "fields, optional base: NAME); wins over --profile."
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the virtual operator's random processes.")] = 0,
    upper_arm_m: Annotated[
        float, typer.Option(help="Upper arm length l_U [m].")
    ] = DEFAULT_UPPER_ARM_M,
    forearm_m: Annotated[float, typer.Option(help="Forearm length l_F [m].")] = DEFAULT_FOREARM_M,
    arm: Annotated[
        str,
        typer.Option(
            help="The arm the person wears the bands on: right or left (the mirror image of a "
            "right arm; the shape is drawn in the same place)."
        ),
    ] = "right",
    duration: DurationOpt = None,
    wait_for: WaitForOpt = None,
    task: Annotated[
        str | None,
        typer.Option(
            help=f"Perform a task instead of a shape: {', '.join(TASKS)} "
            "(the robot runs --scene of the same name and seed)."
        ),
    ] = None,
    interface: Annotated[
        str,
        typer.Option(
            help=f"With --task: {' or '.join(INTERFACES)} (a virtual "
            "Omega.7-like stylus: publishes increments and grip itself)."
        ),
    ] = "armband",
    scale: Annotated[
        float | None,
        typer.Option(
            help="With --task: the mapping scale the operator's plan "
            "assumes, as the sync's --scale (default 1 armband, 100 haptic)."
        ),
    ] = None,
    bands_listen: Annotated[
        str | None,
        typer.Option(
            help="Play the hardware: serve two simulated Myo bands on this local radio "
            "endpoint (tcp/127.0.0.1:PORT) for the ingest's driver (--source myo --radio ...); "
            "the bus gets only ground truth and the script's commands, from the service 'sim'."
        ),
    ] = None,
    shake_upper: Annotated[
        bool,
        typer.Option(
            help="With --bands-listen: the person shakes the upper-arm "
            "band once both bands stream (teleop bands assign's prompt)."
        ),
    ] = False,
    swapped: Annotated[
        bool,
        typer.Option(
            help="With --bands-listen: the bands are worn "
            "swapped (the upper-arm address on the forearm)."
        ),
    ] = False,
    firmware: Annotated[
        str,
        typer.Option(help="With --bands-listen: the bands' firmware version MAJOR.MINOR.PATCH."),
    ] = "1.5.1970",
    stack_min_interval_ms: Annotated[
        float,
        typer.Option(
            help="With --bands-listen: the shortest connection interval the "
            "simulated Bluetooth stack allows [ms] (30: an unconfigured BlueZ)."
        ),
    ] = RadioParams.stack_min_interval_ms,
    packets_per_event: Annotated[
        int,
        typer.Option(
            help="With --bands-listen: notifications per "
            "connection event the simulated adapter carries."
        ),
    ] = RadioParams.packets_per_event,
) -> None:
    """The virtual operator: simulated band IMU, EMG, ground truth and the script's commands."""
    if arm not in ARM_SIDES:
        raise typer.BadParameter("right or left", param_hint="--arm")
    if scale is not None and not scale > 0:
        raise typer.BadParameter("must be positive", param_hint="--scale")
    try:
        version = tuple(int(part) for part in firmware.split("."))
        if len(version) != 3:
            raise ValueError
    except ValueError:
        raise typer.BadParameter(
            "MAJOR.MINOR.PATCH, e.g. 1.5.1970", param_hint="--firmware"
        ) from None
    if not 7.5 <= stack_min_interval_ms <= 4000 or packets_per_event < 1:
        raise typer.BadParameter(
            "need 7.5 <= --stack-min-interval-ms <= 4000 and --packets-per-event >= 1"
        )
    bands = BandsParams(shake=shake_upper, swapped=swapped, firmware=(*version, 2))
    radio = RadioParams(
        stack_min_interval_ms=stack_min_interval_ms, packets_per_event=packets_per_event
    )
    try:
        device = make_device(
            shape,
            path,
            resolve_profile(profile, sensor_profile),
            seed,
            ArmModel(upper_arm_m, forearm_m),
            task,
            interface,
            scale,
            bands_listen,
            bands,
            radio,
            arm,
        )
    except (ValueError, CsvFormatError) as exc:
        raise typer.BadParameter(str(exc)) from exc
    run_device(
        zconf, session, device, duration, wait_for, service="sim" if bands_listen else "ingest"
    )
