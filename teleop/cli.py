"""The ``teleop`` command: run the stack, one service, the router, benchmarks and tools."""

from __future__ import annotations

import importlib
import json
import threading
import time
from pathlib import Path
from typing import Annotated

import typer
import zenoh
from rich.console import Console

from common.cli import (
    DEFAULT,
    BackendOpt,
    ImpairOpt,
    PollIdleOpt,
    RobotIpOpt,
    SessionOpt,
    parse_impair,
)
from common.zenoh_args import zenoh_command
from schemas.keys import SessionKeys
from teleop import router as router_module
from teleop.arm_side import ArmOpt, resolve_arm
from teleop.bench.options import ProfileOpt, SensorProfileFileOpt, check_profile
from teleop.lazy_group import lazy_group

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Armband teleoperation: two IMU + sEMG armbands drive a robot arm over Zenoh.",
    cls=lazy_group(
        {
            "emg": "teleop.emg.cli:emg_app",
            "sim": "sim.node:main",
            "bands": "teleop.bands:bands_app",
            "clutch-key": "teleop.clutch_key:clutch_key",
            "calibrate": "teleop.calibrate:calibrate",
            "rezero": "teleop.calibrate:rezero",
            "lsl-outlet": "teleop.lsl_outlet:lsl_outlet",
            "poll-idle": "teleop.idle_poll:poll_idle",
            "status": "teleop.status:status",
            "params": "teleop.params:params",
            "estop": "teleop.operator_commands:estop",
            "reset": "teleop.operator_commands:reset",
            "engage": "teleop.operator_commands:engage",
            "disengage": "teleop.operator_commands:disengage",
            "release": "teleop.operator_commands:release",
        }
    ),
)
bench_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=None,
    help="Benchmarks: print a table, or JSON with --json.",
    cls=lazy_group(
        {
            "tracking": "teleop.bench.tracking:tracking",
            "latency": "teleop.bench.latency:latency",
            "tasks": "teleop.bench.tasks:tasks",
            "faults": "teleop.bench.faults:faults",
            "calibration": "teleop.bench.calibration:calibration",
            "clutch": "teleop.bench.clutch:clutch",
            "budget": "teleop.bench.error_budget:budget",
        }
    ),
)
app.add_typer(bench_app, name="bench")

#: Every service, by name: ``teleop service <name>`` runs ``services.<name>.node:main``.
SERVICES = ("ingest", "emg", "kinematics", "sync", "robot", "viewer")


@app.command(
    context_settings={
        "allow_extra_args": True,
        "ignore_unknown_options": True,
        "help_option_names": [],
    }
)
def service(
    ctx: typer.Context, name: Annotated[str, typer.Argument(help=f"One of: {', '.join(SERVICES)}.")]
) -> None:
    """Run one service alone (the zenoh session flags and its options follow; try --help)."""
    if name not in SERVICES:
        raise typer.BadParameter(
            f"unknown service {name!r}; choose from {', '.join(SERVICES)}", param_hint="NAME"
        )
    from common.cli import single_command_app

    node = importlib.import_module(f"services.{name}.node")
    single_command_app(node.main)(ctx.args, prog_name=f"teleop service {name}")


app.command("router")(router_module.router)


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def view(
    ctx: typer.Context,
    web: Annotated[
        bool,
        typer.Option("--web", help="Serve rerun's web viewer instead of spawning the native one."),
    ] = False,
    web_port: Annotated[int, typer.Option(help="Port of the web viewer (with --web).")] = 9090,
    grpc_port: Annotated[
        int, typer.Option(help="Port of rerun's gRPC server the web viewer reads (with --web).")
    ] = 9876,
) -> None:
    """Look at a running session in rerun (the viewer service; zenoh flags and --session follow)."""
    from common.cli import single_command_app

    node = importlib.import_module("services.viewer.node")
    rerun = f"serve:{web_port}:{grpc_port}" if web else "spawn"
    if web:
        Console(stderr=True).print(
            f"open {node.web_viewer_url(web_port, grpc_port)} (Ctrl-C to stop)", soft_wrap=True
        )
    single_command_app(node.main)([*ctx.args, "--rerun", rerun], prog_name="teleop view")


@app.command()
@zenoh_command
def record(
    zconf: zenoh.Config,
    file: Annotated[Path, typer.Argument(help="Output .mcap file.")],
    session: SessionOpt = DEFAULT,
    duration: Annotated[
        float | None, typer.Option(help="Stop after this many seconds (default: Ctrl-C).")
    ] = None,
) -> None:
    """Store every message of a session, with its timestamps, in an MCAP file."""
    from teleop.recording.record import McapRecorder

    stop = _stop_on_signals()
    with (
        zenoh.open(zconf) as zs,
        zenoh.open(zconf) as inputs,
    ):  # the robot's inputs on their own link
        rec = McapRecorder(zs, SessionKeys(session), file, inputs_session=inputs)
        Console(stderr=True).print(f"recording teleop/{session}/** to {file} (Ctrl-C to stop)")
        stop.wait(duration)
        rec.close()
    Console(stderr=True).print(f"{rec.count} messages in {file}")


@app.command()
@zenoh_command
def replay(
    zconf: zenoh.Config,
    file: Annotated[Path, typer.Argument(help="An .mcap file written by `teleop record`.")],
    speed: Annotated[float, typer.Option(help="Playback speed factor.")] = 1.0,
    to_session: Annotated[
        str | None, typer.Option(help="Publish under another session id.")
    ] = None,
    only: Annotated[
        list[str] | None,
        typer.Option(
            help="Replay only keys matching this glob on the "
            "part after teleop/<s>/, e.g. 'imu/*' (repeatable)."
        ),
    ] = None,
    exclude: Annotated[
        list[str] | None, typer.Option(help="Skip keys matching this glob (repeatable).")
    ] = None,
    recorded_timestamps: Annotated[
        bool, typer.Option(help="Keep the recorded timestamps instead of shifting them to now.")
    ] = False,
    compare: Annotated[
        bool,
        typer.Option(
            help="Replay the robot host's inputs (default --only: arm/increment, "
            "grip, cmd) into a fresh sync + robot, or with --only robot/target "
            "--only cmd the robot bridge's into a fresh robot alone, and compare the "
            "robot's path with the recorded one; exit code 1 beyond --tolerance-mm."
        ),
    ] = False,
    tolerance_mm: Annotated[
        float, typer.Option(help="With --compare: largest TCP deviation allowed [mm].")
    ] = 1.0,
) -> None:
    """Publish a recording again with its original timing."""
    from teleop.recording.compare import ROBOT_INPUTS, ReplayCheck, as_the_robot_host_took_them
    from teleop.recording.read import read_recording
    from teleop.recording.replay import replay as replay_messages

    if not file.is_file():
        raise typer.BadParameter(f"{file} does not exist", param_hint="FILE")
    if speed <= 0:
        raise typer.BadParameter("must be positive", param_hint="--speed")
    if compare:
        only = only or list(ROBOT_INPUTS)
    stop = _stop_on_signals()
    console = Console(stderr=True)
    with zenoh.open(zconf) as zs:
        try:
            check = ReplayCheck(zs, file, to_session, only, exclude) if compare else None
            time.sleep(0.5)  # let subscribers' interest reach us before the first put
            messages = read_recording(file, only, exclude)
            if compare:  # read before the clock starts (a chunk parsed mid-replay made it 40-100 ms
                # late); increments paced as the recorded sync took them
                messages = (
                    list(messages)
                    if check.robot_alone
                    else as_the_robot_host_took_them(file, list(messages))
                )
            result = replay_messages(
                zs,
                messages,
                speed=speed,
                to_session=to_session,
                stop=stop,
                live_timestamps=not recorded_timestamps,
                realtime=True,
            )
            if check is not None:
                time.sleep(1.0)  # the last states of the replayed robot
                comparison = check.compare(result.clock)
                takes = check.takes_summary(result.clock)
        except ValueError as exc:
            raise typer.BadParameter(str(exc), param_hint="FILE") from exc
    console.print(
        f"replayed {result.count} messages from {file} "
        f"(at most {result.max_late_s * 1e3:.1f} ms late)"
    )
    if check is not None:
        if missing := check.missing_summary():
            console.print(missing)
        if takes:
            console.print(takes, soft_wrap=True)
        console.print(comparison.summary(), soft_wrap=True)
        if comparison.max_deviation_m > tolerance_mm / 1e3:
            raise typer.Exit(1)


def _stop_on_signals() -> threading.Event:
    from common.service import set_on_signals

    stop = threading.Event()
    set_on_signals(stop, "teleop")
    return stop


@app.command()
def up(
    duration: Annotated[
        float | None,
        typer.Option(
            help="Length of the operator's script [s] (default "
            "20 s; with --device myo or lsl: until Ctrl-C)."
        ),
    ] = None,
    shape: Annotated[str, typer.Option(help="square, triangle, circle or pentagram.")] = "square",
    path: Annotated[
        Path | None, typer.Option(help="Wrist path CSV (t_s,x_m,y_m,z_m) instead of a shape.")
    ] = None,
    imu: Annotated[
        Path | None,
        typer.Option(help="Replay band quaternions CSV instead of the virtual operator."),
    ] = None,
    profile: ProfileOpt = "paper",
    sensor_profile: SensorProfileFileOpt = None,
    filter: Annotated[str, typer.Option("--filter", help="Sync filter: paper or best.")] = "best",
    scale: Annotated[float, typer.Option(help="Mapping scale, human wrist to robot TCP.")] = 1.0,
    seed: Annotated[int, typer.Option(help="Seed of the virtual operator.")] = 0,
    rerun: Annotated[str, typer.Option(help="spawn, save:FILE, serve or none.")] = "none",
    emg_model: Annotated[
        Path | None,
        typer.Option(help="Trained grasp model (skops); default: calibrate from the stream."),
    ] = None,
    session: Annotated[str, typer.Option(help="Session id.")] = "demo",
    port: Annotated[
        int, typer.Option(help="Router TCP port on 127.0.0.1 (0: any free port).")
    ] = 7447,
    log_dir: Annotated[Path, typer.Option(help="Where each process writes its log.")] = Path(
        "out/logs"
    ),
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    impair: ImpairOpt = None,
    poll_idle: PollIdleOpt = False,
    backend: BackendOpt = "mujoco",
    robot_ip: RobotIpOpt = None,
    device: Annotated[
        str,
        typer.Option(
            help="The input: sim (the virtual operator), myo (two Myo bands, from "
            "the saved assignment: teleop bands assign) or lsl (LSL streams)."
        ),
    ] = "sim",
    sim_bands: Annotated[
        bool,
        typer.Option(
            help="With --device myo: the virtual operator wears simulated "
            "Myo bands, read by the real driver over the local radio."
        ),
    ] = False,
    bands: Annotated[
        Path | None,
        typer.Option(
            help="With --device myo: the band assignment file "
            "(default ~/.config/armband-teleop/bands.json)."
        ),
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(help="The person's band calibration (teleop calibrate) for the kinematics."),
    ] = None,
    clutch: Annotated[
        str | None,
        typer.Option(
            help="With --device myo: hands-free clutch from the forearm's EMG: "
            "double-squeeze (two short squeezes within 0.6 s engage / disengage)."
        ),
    ] = None,
    arm: ArmOpt = None,
) -> None:
    """Start a router and every service as processes, run the operator's script, print a summary."""
    from teleop.idle_poll import idle_polling
    from teleop.status import attach_board, fault_counters
    from teleop.up import StackOptions, check_backend, run_stack, tracking_table

    if shape not in ("square", "triangle", "circle", "pentagram"):
        raise typer.BadParameter(f"unknown shape {shape!r}", param_hint="--shape")
    check_backend(backend, robot_ip)
    profile = check_profile(profile, sensor_profile).name
    if device not in ("sim", "myo", "lsl"):
        raise typer.BadParameter(
            f"unknown device {device!r}: sim, myo or lsl", param_hint="--device"
        )
    if sim_bands and device != "myo":
        raise typer.BadParameter(
            "simulated bands are Myo bands: --device myo --sim-bands", param_hint="--sim-bands"
        )
    if clutch is not None and device != "myo":
        raise typer.BadParameter(
            "the EMG clutch reads the forearm band: --device myo", param_hint="--clutch"
        )
    real = device != "sim" and not sim_bands
    # the saved assignment says which arm the real bands are on; the virtual operator's is --arm
    arm = (
        resolve_arm(arm, bands)
        if device == "myo" and not sim_bands
        else resolve_arm(arm or "right")
    )
    opts = StackOptions(
        session=session,
        shape=shape,
        path=path,
        imu=imu,
        profile=profile,
        sensor_profile=sensor_profile,
        filter=filter,
        scale=scale,
        seed=seed,
        duration_s=duration if duration or real else 20.0,
        rerun=rerun,
        emg_model=emg_model,
        port=port,
        log_dir=log_dir,
        impair=parse_impair(impair),
        backend=backend,
        robot_ip=robot_ip,
        device=device,
        sim_bands=sim_bands,
        bands=bands,
        calibration=calibration,
        ingest_args=("--clutch", clutch) if clutch else (),
        arm=arm,
    )
    console = Console()
    if real:
        Console(stderr=True).print(
            f"input: {device}; hold the arm straight forward for 1 s (the kinematics' reference), "
            "then relax 2.5 s and make a fist 2 s (the grasp model's calibration, unless "
            "--emg-model); engage with a clutch (teleop engage, or --clutch). Ctrl-C stops."
        )
    with idle_polling(poll_idle, Console(stderr=True)):
        run = run_stack(opts, console=Console(stderr=True), probe=attach_board)
    result, stack = run.result, run.stack
    faults = fault_counters(run.probes[session].report(time.time_ns()))
    if real:  # no ground truth to score against
        console.print(
            "faults counted by the services: "
            + (", ".join(f"{k} = {v}" for k, v in faults.items()) or "none"),
            style="yellow" if faults else None,
        )
        return
    metrics = result.metrics()
    if json_out:
        print(
            json.dumps(
                {
                    "shape": shape,
                    "filter": filter,
                    "profile": profile,
                    "arm": arm,
                    "tracking": metrics,
                    "restarts": stack.restarts,
                    "faults": faults,
                },
                indent=2,
            )
        )
        return
    console.print(
        tracking_table(
            f"Tracking: operator wrist vs robot TCP ({filter} filter, {profile} profile, "
            f"{arm} arm)",
            {str(path or imu or shape): result},
        )
    )
    console.print(
        f"{len(result.t_s)} robot samples over {result.t_s[-1]:.1f} s; logs in {log_dir}/"
    )
    console.print(
        "faults counted by the services: "
        + (", ".join(f"{k} = {v}" for k, v in faults.items()) or "none"),
        style="yellow" if faults else None,
    )
    if rerun.startswith("save:"):
        rrd = Path(rerun.split(":", 1)[1])
        size = rrd.stat().st_size if rrd.exists() else 0
        console.print(f"rerun recording: {rrd} ({size / 1e6:.1f} MB) — open it with `rerun {rrd}`")
