"""``teleop bench tracking``: the paper's Table I, on the real processes over zenoh.

The virtual operator publishes its true wrist path (T_H) and engages by its script. A replayed
recording (``--imu``) has neither: T_H is then the wrist path its bands measure (eq. 2 of the
calibrated quaternions, the ``wrist_position_m`` of every ArmIncrement), which is what the paper's
Table I compares with, and the bench engages ``--engage-s`` after the recording's first sample.
"""

from __future__ import annotations

import json
import threading
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from common.arm_model import ARM_SIDES, ArmModel
from common.bus import Bus
from common.cli import BackendOpt, ImpairOpt, RobotIpOpt, parse_impair
from schemas.keys import SessionKeys
from schemas.messages import ArmIncrement, Command, CommandKind, ImuSample, OperatorTruth
from services.robot import RobotParams
from sim.script import PATH_START_S
from sim.virtual import make_script
from teleop.bench.offline_chain import OfflineOptions, run_offline
from teleop.bench.options import ProfileOpt, SensorProfileFileOpt, check_profile, parse_seeds
from teleop.bench.plots import plot_tracking
from teleop.tracking import AXES, TrackingResult
from teleop.up import (
    StackOptions,
    check_backend,
    metrics_table,
    run_stack,
    shape_start_tcp,
    tracking_table,
)

SHAPES = ("square", "triangle", "circle", "pentagram")
#: The operator's script per run: calibration (4.5 s), move to start, engage at 6 s, the shape,
#: a hold.
RUN_DURATION_S = 24.0
#: When the bench engages a replayed recording: seconds after its first sample (the virtual
#: operator's script engages at 6 s, once calibrated and still at the start pose).
RECORDING_ENGAGE_S = 6.0


class RecordingReference:
    """For a replayed recording: publishes the measured wrist path as the session's OperatorTruth
    and sends ENGAGE once the recording has played ``engage_s`` (in its own sample time)."""

    def __init__(self, bus: Bus, keys: SessionKeys, engage_s: float):
        self._session = keys.session
        self._truth = bus.publisher(keys.operator_truth)
        self._command = bus.publisher(keys.command)
        self._engage_ns = int(engage_s * 1e9)
        self._lock = threading.Lock()
        self._first_sample_ns: int | None = None
        self._seq = 0
        self.engaged = False
        bus.subscribe(keys.imu_forearm, ImuSample, self._on_sample)
        bus.subscribe(keys.arm_increment, ArmIncrement, self._on_increment)

    def _on_sample(self, msg: ImuSample, _key: str) -> None:
        with self._lock:
            if self._first_sample_ns is None:
                self._first_sample_ns = msg.source_ts_ns

    def _on_increment(self, inc: ArmIncrement, _key: str) -> None:
        with self._lock:
            seq, self._seq = self._seq, self._seq + 1
            engage = (
                not self.engaged
                and self._first_sample_ns is not None
                and inc.source_ts_ns - self._first_sample_ns >= self._engage_ns
            )
            self.engaged |= engage
        self._truth.put(
            OperatorTruth(
                session=self._session,
                seq=seq,
                source_ts_ns=inc.source_ts_ns,
                wrist_position_m=inc.wrist_position_m,
                forearm_quaternion=inc.forearm_quaternion,
                grip_intent=False,
            )
        )
        if engage:
            self._command.put(
                Command(
                    session=self._session,
                    seq=0,
                    source_ts_ns=inc.source_ts_ns,
                    kind=CommandKind.ENGAGE,
                    issuer="bench",
                )
            )


#: Where the robot starts for the human family [m, Σ_MB]: the operator's reach (0.55 m, 0.28 m at
#: scale 0.5) around the start pose then lies in the Panda's dexterous region, in front of the base.
HUMAN_START_TCP = (0.45, 0.0, 0.40)


def robot_options(
    ik: str | None,
    limits: str | None,
    orientation: str | None,
    rotation_scale: float | None,
) -> tuple[list[str], dict]:
    """The robot service's options and the RobotParams fields of the same choices
    (None: its default)."""
    args, fields = [], {}
    for flag, field, value in (
        ("--ik", "ik_solver", ik),
        ("--orientation", "orientation_mode", orientation),
        ("--rotation-scale", "orientation_scale", rotation_scale),
    ):
        if value is not None:
            args += [flag, str(value)]
            fields[field] = value
    if limits is not None:
        args += ["--limits", limits]
    return args, fields


def aggregate(per_seed: list[dict]) -> tuple[dict, dict]:
    """Median and worst (largest) over seeds of every number of per-shape metrics, same shape."""

    def combine(values: list, how) -> object:
        if isinstance(values[0], dict):
            return {k: combine([v[k] for v in values], how) for k in values[0]}
        finite = [v for v in values if np.isfinite(v)]
        return float(how(finite)) if finite else float("nan")

    return combine(per_seed, np.median), combine(per_seed, np.max)


def _offline_run(args: tuple) -> tuple[dict, dict]:
    """One offline run (in a worker process): (TCP metrics, target metrics)."""
    options, robot_params = args
    chain = run_offline(options, robot_params)
    return chain["tcp"], chain["target"]


def tracking(
    shape: Annotated[str, typer.Option(help="square, triangle, circle, pentagram or all.")] = "all",
    family: Annotated[
        str | None,
        typer.Option(
            help="'human': the generated fast, large arm motions of sim/human_motions.py instead "
            "of shapes (with the time per robot status code and the motion-to-motion delay)."
        ),
    ] = None,
    ik: Annotated[str | None, typer.Option(help="The robot's IK: qp or dls.")] = None,
    limits: Annotated[
        str | None, typer.Option(help="The robot's limits: sim, datasheet or conservative.")
    ] = None,
    orientation: Annotated[
        str | None, typer.Option(help="Orientation mapping: full, yaw or none.")
    ] = None,
    rotation_scale: Annotated[
        float | None, typer.Option(help="Scale of the mapped rotation.")
    ] = None,
    path: Annotated[
        Path | None, typer.Option(help="Wrist path CSV (t_s,x_m,y_m,z_m) instead of shapes.")
    ] = None,
    imu: Annotated[
        Path | None, typer.Option(help="Recorded band quaternions CSV instead of shapes.")
    ] = None,
    filter: Annotated[str, typer.Option("--filter", help="Sync filter: paper or best.")] = "best",
    profile: ProfileOpt = "paper",
    sensor_profile: SensorProfileFileOpt = None,
    scale: Annotated[float, typer.Option(help="Mapping scale human -> robot.")] = 1.0,
    seed: Annotated[int, typer.Option(help="Seed of the virtual operator.")] = 0,
    seeds: Annotated[
        str | None,
        typer.Option(
            help="Several seeds (0-9, 0,3,5): every shape for each; JSON adds "
            "median and worst. Publish on 0-9; tune on >= 100."
        ),
    ] = None,
    jobs: Annotated[
        int, typer.Option(min=1, max=8, help="With --offline: runs in parallel processes.")
    ] = 1,
    duration: Annotated[
        float | None,
        typer.Option(
            help="Length of each run's operator script [s] (default: "
            f"{RUN_DURATION_S:g}; offline: the path's end + {OFFLINE_TAIL_S:g} s)."
        ),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option(help="Write one PNG per run into this folder.")
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
    impair: ImpairOpt = None,
    engage_s: Annotated[
        float,
        typer.Option(help="With --imu: engage this long after the recording's first sample [s]."),
    ] = RECORDING_ENGAGE_S,
    offline: Annotated[
        bool,
        typer.Option(
            help="Run the chain in simulated time in this process (no network, "
            "deterministic) and score the sync's target as well as the TCP."
        ),
    ] = False,
    log_dir: Annotated[Path, typer.Option(help="Per-process logs.")] = Path("out/bench-tracking"),
    backend: BackendOpt = "mujoco",
    robot_ip: RobotIpOpt = None,
    arm: Annotated[
        str,
        typer.Option(
            help="The arm the bands are worn on (right or left): the virtual operator's (the "
            "shapes are drawn in the same place), told to the kinematics and emg services too."
        ),
    ] = "right",
) -> None:
    """Per shape, S_RMSE and S_MAE per axis between the operator's wrist and the robot's TCP [m],
    over the drawn path (every sample after the engage counts), the TCP's orientation error, the
    motion-to-motion delay and how long the robot was not following."""
    if shape != "all" and shape not in SHAPES:
        raise typer.BadParameter(
            f"unknown shape {shape!r}; choose from {', '.join(SHAPES)} or all", param_hint="--shape"
        )
    check_backend(backend, robot_ip)
    if arm not in ARM_SIDES:
        raise typer.BadParameter("right or left", param_hint="--arm")
    if offline and backend != "mujoco":
        raise typer.BadParameter(
            "--offline runs the MuJoCo Panda in simulated time", param_hint="--offline"
        )
    if offline and (imu is not None or impair):
        raise typer.BadParameter(
            "--offline runs the virtual operator without a network: no --imu, no --impair",
            param_hint="--offline",
        )
    resolved = check_profile(profile, sensor_profile)
    seed_list = parse_seeds(seeds) if seeds is not None else [seed]
    lengths: dict[str, float] = {}
    if family is not None and family != "human":
        raise typer.BadParameter(f"unknown family {family!r}; choose human", param_hint="--family")
    args, fields = robot_options(ik, limits, orientation, rotation_scale)
    robot_params = RobotParams.with_limits(limits or "sim", **fields)
    if family == "human":
        from sim.human_motions import (
            MOTIONS,
            write_path_csv,
        )  # the tools may use the simulated world

        runs = {m: dict(path=write_path_csv(m, log_dir / "human")) for m in MOTIONS}
        # each run as long as its motion and a second's hold: still time would dilute the scores
        lengths = {
            m: PATH_START_S + float(np.loadtxt(r["path"], delimiter=",", skiprows=1)[-1, 0]) + 1.0
            for m, r in runs.items()
        }
        args += ["--start-tcp", ",".join(f"{c:g}" for c in HUMAN_START_TCP)]
        robot_params = robot_params.model_copy(update={"start_tcp_position_m": HUMAN_START_TCP})
    elif path is not None or imu is not None:
        runs = {str(path or imu): dict(path=path, imu=imu)}
    else:
        runs = {s: dict(shape=s) for s in (SHAPES if shape == "all" else (shape,))}
    console = Console(stderr=True)
    label = f"filter {filter}, profile {resolved.name}, {arm} arm"
    results: dict[int, dict] = {s: {} for s in seed_list}
    targets: dict[int, dict] = {s: {} for s in seed_list}
    if offline:
        jobs_list = [
            (
                s,
                name,
                OfflineOptions(
                    shape=inputs.get("shape", "square"),
                    path=inputs.get("path"),
                    filter=filter,
                    profile=resolved,
                    scale=scale,
                    seed=s,
                    duration_s=duration
                    if duration is not None
                    else lengths.get(name) or _offline_duration(inputs),
                    arm=arm,
                ),
            )
            for s in seed_list
            for name, inputs in runs.items()
        ]
        shape_params = {
            name: robot_params
            if "shape" not in inputs
            else robot_params.model_copy(
                update={"start_tcp_position_m": shape_start_tcp(inputs["shape"])}
            )
            for name, inputs in runs.items()
        }
        console.print(
            f"[bold]{len(jobs_list)} offline runs[/bold]: "
            f"{label}, seeds {seed_list}, {jobs} at a time"
        )
        with ProcessPoolExecutor(jobs) if jobs > 1 else _InProcess() as pool:
            for (s, name, _), (tcp, target) in zip(
                jobs_list, pool.map(_offline_run, [(o, shape_params[n]) for _, n, o in jobs_list])
            ):
                results[s][name], targets[s][name] = tcp, target
                console.print(f"  seed {s} {name}: " + _brief(tcp))
    else:
        for s in seed_list:
            for name, inputs in runs.items():
                console.print(f"[bold]run[/bold] {name}: {label}, seed {s}")
                opts = StackOptions(
                    session="bench",
                    profile=profile,
                    sensor_profile=sensor_profile,
                    filter=filter,
                    scale=scale,
                    seed=s,
                    duration_s=duration or lengths.get(name, RUN_DURATION_S),
                    log_dir=log_dir / name.replace("/", "_"),
                    impair=parse_impair(impair),
                    backend=backend,
                    robot_ip=robot_ip,
                    robot_args=tuple(args),
                    arm=arm,
                    **inputs,
                )
                probe = (
                    (lambda bus, keys: RecordingReference(bus, keys, engage_s))
                    if imu is not None
                    else None
                )
                results[s][name] = run_stack(opts, console=console, probe=probe).result
                console.print(f"  seed {s} {name}: " + _brief(results[s][name]))
    if plot is not None:
        for s in seed_list:
            for name, result in results[s].items():
                png = plot_tracking(
                    result,
                    f"{name} — {label}, seed {s}",
                    plot
                    / (
                        f"{Path(name).stem}_{filter}_{resolved.name}"
                        + (f"_seed{s}" if len(seed_list) > 1 else "")
                        + ("_offline" if offline else "")
                        + ".png"
                    ),
                )
                console.print(f"  plot: {png}")
    if json_out:
        first = seed_list[0]
        out = {
            "filter": filter,
            "profile": resolved.name,
            "arm": arm,
            "seed": first,
            "scale": scale,
            "offline": offline,
            "backend": backend,
            "robot": robot_params.model_dump(
                include={
                    "ik_solver",
                    "orientation_mode",
                    "orientation_scale",
                    "ee_speed_limit_m_s",
                    "ee_accel_limit_m_s2",
                }
            ),
            "shapes": {n: r.metrics() for n, r in results[first].items()},
            "status_share": {n: r.status_share for n, r in results[first].items()},
        }
        if offline:
            out["targets"] = {n: r.metrics() for n, r in targets[first].items()}
        if len(seed_list) > 1:
            out["seeds"] = {
                str(s): {n: r.metrics() for n, r in results[s].items()} for s in seed_list
            }
            median, worst = aggregate(
                [{n: r.metrics() for n, r in results[s].items()} for s in seed_list]
            )
            out["median"], out["worst"] = median, worst
        print(json.dumps(out, indent=2))
        return
    if len(seed_list) == 1:
        first = seed_list[0]
        if family is None:  # the family's runs are too many columns for Table I's form
            Console().print(
                tracking_table(
                    f"Tracking (Table I form): {label}, backend {backend}, seed {first}",
                    results[first],
                )
            )
            if offline:
                Console().print(
                    tracking_table(
                        f"The sync's target alone (before the robot): filter {filter}",
                        targets[first],
                    )
                )
        Console(width=160).print(motion_table(results[first], targets[first] if offline else None))
        return
    median, worst = aggregate([{n: r.metrics() for n, r in results[s].items()} for s in seed_list])
    Console().print(metrics_table(f"Tracking: {label}, median over seeds {seeds}", median))
    Console().print(metrics_table(f"Tracking: {label}, worst seed of {seeds} (per figure)", worst))


#: Offline runs stop this long after the drawn path ends [s]
#: (the score's window ends with the path).
OFFLINE_TAIL_S = 1.5


def _offline_duration(inputs: dict) -> float:
    return (
        make_script(ArmModel(), inputs.get("shape", "square"), inputs.get("path")).path_end_s
        + OFFLINE_TAIL_S
    )


def _brief(result: TrackingResult) -> str:
    m = result.metrics()
    return (
        " ".join(f"{a.upper()} {1e3 * m[a]['rmse_m']:.2f}" for a in AXES)
        + f" mm, orient {m['orientation_rmse_deg']:.2f}°,"
        f" delay {m['motion_delay_ms']:.0f} ms, not following {m['not_following_s']:.2f} s"
    )


class _InProcess:
    """A stand-in for a process pool that maps in this process (--jobs 1)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    @staticmethod
    def map(fn, items):
        return map(fn, items)


#: the statuses the family's goal is judged on: the robot stopped following the motion
HALTS = ("SINGULARITY_HALT", "JOINT_LIMIT")


def motion_table(
    results: dict[str, TrackingResult], targets: dict[str, TrackingResult] | None = None
) -> Table:
    """Per run: S_RMSE per axis (and the sync's target's, offline), the motion-to-motion delay, and
    the share of the time since engaging in the halting
    statuses and in each other one that occurred."""
    statuses = sorted({s for r in results.values() for s in r.status_share} - {"OK", *HALTS})
    table = Table(
        title="Per run: S_RMSE [mm], motion-to-motion "
        "delay, time per robot status [% since engaging]"
    )
    columns = [
        "run",
        "S_RMSE x/y/z",
        *(["target's x/y/z"] if targets else []),
        "delay [ms]",
        "HALT+JOINT_LIMIT",
        *(s.replace("SINGULARITY_", "SING_") for s in statuses),
    ]
    for column in columns:
        table.add_column(column, justify="left" if column == "run" else "right")

    def rmse_mm(r: TrackingResult) -> str:
        return "/".join(f"{m['rmse_m'] * 1e3:.1f}" for m in r.metrics().values())

    for name, r in results.items():
        share = r.status_share
        table.add_row(
            Path(name).stem,
            rmse_mm(r),
            *([rmse_mm(targets[name])] if targets else []),
            f"{r.delay_s() * 1e3:.0f}",
            f"{100 * sum(share.get(h, 0) for h in HALTS):.2f}",
            *(f"{100 * share.get(s, 0):.1f}" for s in statuses),
        )
    delays = [r.delay_s() for r in results.values()]
    table.caption = f"median delay {np.nanmedian(delays) * 1e3:.0f} ms"
    return table
