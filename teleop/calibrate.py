"""``teleop calibrate`` (the two-pose band calibration, saved per person) and ``teleop rezero``.

calibrate
    Reads both bands' live IMU stream from the bus, prompts "let the arm hang" then "arm straight
    forward", captures each pose once it has been held still for ``--hold`` seconds, estimates
    each band's heading offset and mount (``services.kinematics.calibration``) and saves them to
    ``~/.config/armband-teleop/calibration/<person>.json`` (``--out`` elsewhere). Last
    (``--check-swap``, the default) it asks for an elbow bend: the band that turns is the
    forearm's, so a pair worn swapped (the upper-arm band on the forearm) is reported and nothing
    is saved. Start kinematics with ``--calibration FILE``. It declares the liveliness token
    ``calibrate``, so a scripted source can wait for it: ``python -m sim --shape
    calibration --wait-for calibrate`` (the virtual operator performs the poses).

rezero
    Publishes Command REZERO: the kinematics service re-estimates the bands' headings while the
    operator holds the arm straight forward, and starts a new increment chain so the robot does
    not move (``services.kinematics.rezero``). Waits for the kinematics' stats to say whether the
    re-zero was applied, refused or ignored.
"""

from __future__ import annotations

import getpass
import json
import re
import threading
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
import zenoh
from rich.console import Console
from rich.table import Table

from common.bus import Bus
from common.cli import DEFAULT, SessionOpt
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.keys import SessionKeys
from schemas.messages import Band, Command, CommandKind, ImuSample, ServiceStats
from services.kinematics import PROMPTS, GuidedCalibration, ImuPairer, Step, calibration_file
from teleop.arm_side import ArmOpt, resolve_arm

err = Console(stderr=True)


@zenoh_command
def calibrate(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    person: Annotated[
        str, typer.Option(help="Whose calibration (file name); default: the login name.")
    ] = "",
    out: Annotated[
        Path | None,
        typer.Option(
            help="Where to save (default ~/.config/armband-teleop/calibration/<person>.json)."
        ),
    ] = None,
    hold: Annotated[float, typer.Option(help="Seconds each pose must be held still.")] = 2.0,
    max_spread_deg: Annotated[
        float, typer.Option(help="Stillness: largest angle of a sample from the pose's mean [deg].")
    ] = 3.0,
    timeout: Annotated[
        float, typer.Option(help="Give up if a pose is not held within this many seconds.")
    ] = 60.0,
    force: Annotated[bool, typer.Option(help="Save even if the poses were not as asked.")] = False,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the saved calibration as JSON.")
    ] = False,
    check_swap: Annotated[
        bool,
        typer.Option(
            help="Last, ask for an elbow bend and check from the motion "
            "that the upper-arm and forearm bands are not swapped."
        ),
    ] = True,
    arm: ArmOpt = None,
) -> None:
    """Calibrate the bands (heading offset and how each sits on the arm) from two poses;
    save it per person."""
    arm = resolve_arm(arm)
    person = person or getpass.getuser()
    if not re.fullmatch(calibration_file.PERSON_PATTERN, person):
        raise typer.BadParameter("use 1-64 of letters, digits, _ . -", param_hint="--person")
    path = out or calibration_file.default_path(person)
    procedure = GuidedCalibration(hold, max_spread_deg)
    pairer = ImuPairer()
    lock, captured = threading.Lock(), threading.Event()
    received = {band: 0 for band in Band}
    latest: dict[Band, tuple] = {}

    def on_imu(band: Band, msg: ImuSample) -> None:
        with lock:
            received[band] += 1
            latest[band] = msg.quaternion
            add = pairer.add_upper if band is Band.UPPER else pairer.add_forearm
            for pair in add(msg.source_ts_ns, msg.quaternion):
                if procedure.add(pair.source_ts_ns, pair.q_upper, pair.q_forearm) is not None:
                    captured.set()

    with ServiceContext("calibrate", zconf, session) as ctx:
        for band in Band:
            ctx.bus.subscribe(
                ctx.keys.imu(band.value), ImuSample, lambda m, _k, b=band: on_imu(b, m)
            )
        ctx.ready()  # the liveliness token: a scripted operator waiting for us starts now
        for step in (Step.HANG, Step.FORWARD):
            err.print(f"[bold]{PROMPTS[step]}[/bold] ({arm} arm; hold {hold:g} s)")
            deadline = time.monotonic() + timeout
            while procedure.step is step and ctx.running and time.monotonic() < deadline:
                captured.wait(0.5)
                captured.clear()
            if not ctx.running:
                raise typer.Exit(130)
            if procedure.step is step:
                with lock:
                    seen = dict(received)
                hint = (
                    "no IMU data from the bands: is ingest running, on this session?"
                    if not all(seen.values())
                    else "the pose was not held still (spread "
                    f"{procedure.last_spread_deg:.1f}° > {max_spread_deg:g}°)"
                )
                err.print(f"[red]no {step.value} pose within {timeout:g} s[/red]: {hint}")
                raise typer.Exit(1)
            err.print(f"  captured the {step.value} pose")
        if check_swap:
            _check_not_swapped(ctx, lock, latest, timeout)
    result = procedure.result
    problems = result.problems()
    for problem in problems:
        err.print(f"[yellow]{problem}[/yellow]")
    if problems and not force:
        err.print("[red]not saved[/red]: repeat the calibration (or --force)")
        raise typer.Exit(1)
    saved = calibration_file.save(
        calibration_file.CalibrationFile.from_result(person, result, arm), path
    )
    if json_out:
        print(saved.read_text(), end="")
        return
    table = Table(title=f"Band calibration of {person} ({arm} arm)")
    for column in (
        "band",
        "heading offset [deg]",
        "mount roll [deg]",
        "mount tilt [deg]",
        "forward elevation [deg]",
        "spread hang / forward [deg]",
    ):
        table.add_column(column, justify="right")
    data = calibration_file.load(saved)
    for name, band in (("upper arm", data.upper), ("forearm", data.forearm)):
        table.add_row(
            name,
            f"{band.heading_offset_deg:+.1f}",
            f"{band.mount_roll_deg:+.1f}",
            f"{band.mount_tilt_deg:.1f}",
            f"{band.forward_elevation_deg:+.1f}",
            f"{band.hang_spread_deg:.1f} / {band.forward_spread_deg:.1f}",
        )
    Console().print(table)
    err.print(
        f"saved {saved}; use it with: teleop service kinematics --arm {arm} --calibration {saved}"
    )


#: The elbow bend the swap check waits for: the band
#: that turned this far first is the forearm's [deg].
BEND_DEG = 60.0


def bands_swapped(upper_turn_deg: float, forearm_turn_deg: float) -> bool:
    """An elbow bend turns the forearm, not the upper arm: True when the band streaming as the
    upper arm's turned more."""
    return upper_turn_deg > forearm_turn_deg


def _check_not_swapped(
    ctx: ServiceContext, lock: threading.Lock, latest: dict, timeout: float
) -> None:
    """Ask for an elbow bend; exit 1 (nothing saved)
    when the bands' motion says they are swapped."""
    from common.quaternion import angle_between

    err.print(
        "[bold]Now bend the elbow: forearm straight up, the "
        "upper arm still[/bold] (checks which band is where)"
    )
    with lock:
        reference = dict(latest)
    deadline = time.monotonic() + timeout
    turns = {band: 0.0 for band in Band}
    while ctx.running and time.monotonic() < deadline and max(turns.values()) < BEND_DEG:
        time.sleep(0.05)
        with lock:
            turns = {
                band: float(np.degrees(angle_between(reference[band], latest[band])))
                for band in Band
            }
    if not ctx.running:
        raise typer.Exit(130)
    if max(turns.values()) < BEND_DEG:
        err.print(
            f"[red]no elbow bend within {timeout:g} s[/red] (the bands turned "
            f"{turns[Band.UPPER]:.0f}° and {turns[Band.FOREARM]:.0f}°); repeat, or --no-check-swap"
        )
        raise typer.Exit(1)
    if bands_swapped(turns[Band.UPPER], turns[Band.FOREARM]):
        err.print(
            "[red]the bands look swapped[/red]: at the elbow bend the band streaming as the upper "
            f"arm's turned {turns[Band.UPPER]:.0f}°, the forearm's {turns[Band.FOREARM]:.0f}°. "
            "Swap them on the arm, or run `teleop bands assign` again; not saved"
        )
        raise typer.Exit(1)
    err.print(
        "  the bands are where they should be (forearm turned "
        f"{turns[Band.FOREARM]:.0f}°, upper arm {turns[Band.UPPER]:.0f}°)"
    )


@zenoh_command
def rezero(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    countdown: Annotated[
        float, typer.Option(help="Seconds to get into the pose before the re-zero starts.")
    ] = 3.0,
    timeout: Annotated[
        float, typer.Option(help="Longest wait for the kinematics service's answer [s].")
    ] = 5.0,
) -> None:
    """Remove the bands' heading drift: hold the arm straight forward; the robot does not move."""
    keys = SessionKeys(session)
    latest: dict[str, int] = {}
    got_stats = threading.Event()

    def on_stats(msg: ServiceStats, _key: str) -> None:
        latest.clear()
        latest.update(msg.counters)
        got_stats.set()

    outcomes = ("rezeros", "rezeros_refused", "rezeros_ignored")
    with zenoh.open(zconf) as zs:
        bus = Bus(zs, "rezero")
        bus.subscribe(keys.stats("kinematics"), ServiceStats, on_stats)
        commands = bus.publisher(keys.command)
        err.print(f"[bold]{PROMPTS[Step.FORWARD]}[/bold]")
        if not got_stats.wait(max(countdown, 1.5)):
            err.print(f"[red]no kinematics service on session {session}[/red]")
            raise typer.Exit(1)
        before = {k: latest.get(k, 0) for k in outcomes}
        commands.put(
            Command(
                session=session,
                seq=0,
                source_ts_ns=time.time_ns(),
                kind=CommandKind.REZERO,
                issuer="teleop rezero",
            )
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            got_stats.clear()
            got_stats.wait(0.5)
            changed = [k for k in outcomes if latest.get(k, 0) > before[k]]
            if changed:
                break
        else:
            err.print("[red]no answer from the kinematics service[/red]")
            raise typer.Exit(1)
    if changed[0] == "rezeros":
        deltas = [latest.get(f"last_rezero_{b.value}_mdeg", 0) / 1000 for b in Band]
        print(
            json.dumps(
                {
                    "rezeroed": True,
                    "heading_drift_removed_deg": dict(zip(("upper", "forearm"), deltas)),
                }
            )
        )
    else:
        err.print(
            f"[red]re-zero {changed[0].split('_')[1]}[/red]: see the kinematics "
            "log (hold the arm straight forward and level, still, and try again)"
        )
        raise typer.Exit(1)
