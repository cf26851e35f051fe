"""``teleop up``: the whole stack on this host, the virtual operator driving it."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import psutil
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from common.arm_model import ArmModel
from common.bus import Bus
from common.impair import Impairment
from schemas.keys import SessionKeys
from services.kinematics import DEFAULT_RISE_M_PER_DEG
from sim.paths import shape_path
from sim.script import PATH_START_S
from sim.virtual import make_script
from teleop.stack import ServiceSpec, Stack
from teleop.tracking import AXES, TrackingResult, TrackRecorder

log = logging.getLogger("up")

#: The input's processes, started once the pipeline is alive: the ingest, and sim's simulated bands.
OPERATORS = ("ingest", "sim")
#: Services that must be alive before the operator starts, in start order.
PIPELINE = ("robot", "sync", "kinematics", "emg")
#: The virtual operator's calibration phase that the emg service trains from (see sim.script).
DEMO_EMG_CALIBRATION = "rest:2.5,fist:2.0"
#: Where a shape's box (0.30 m wide and tall, in the y-z plane; sim.paths) has its bottom
#: centre in the robot's base frame [m]: the whole box then lies where the Panda, TCP pointing down,
#: is far from singular (Jacobian condition number <= 10.4; from its ready pose the square's top
#: corner would be at z 0.79 m, beyond the singularity halt at ~0.75 m).
SHAPE_BOX_BOTTOM_CENTRE_M = (0.307, 0.0, 0.30)


def check_backend(backend: str, robot_ip: str | None) -> None:
    """typer.BadParameter for an unknown backend or an address without the franka backend."""
    from services.robot import BACKENDS

    if backend not in BACKENDS:
        raise typer.BadParameter(
            f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}",
            param_hint="--backend",
        )
    if robot_ip is not None and backend != "franka":
        raise typer.BadParameter("an arm's address needs --backend franka", param_hint="--robot-ip")


def shoulder_rise_m_per_deg(filter_name: str) -> float:
    """The kinematics' shoulder model for a sync filter: ``paper`` is the paper's pipeline, eq. (2)
    from a fixed shoulder; ours adds the shoulder's rise with the upper arm's elevation."""
    return 0.0 if filter_name == "paper" else DEFAULT_RISE_M_PER_DEG


def shape_start_tcp(shape: str) -> tuple[float, float, float]:
    """Where the robot starts for a shape [m, Σ_MB]: the shape's first point, its box placed at
    :data:`SHAPE_BOX_BOTTOM_CENTRE_M` (the operator engages at the first point, so the TCP draws
    the shape from there)."""
    start_offset, _ = shape_path(shape)
    return tuple(float(c + o) for c, o in zip(SHAPE_BOX_BOTTOM_CENTRE_M, start_offset))


@dataclass
class StackOptions:
    """What to run: the operator's input, the pipeline's choices, and where output goes."""

    session: str = "demo"
    shape: str = "square"
    path: Path | None = None  # wrist path CSV for the virtual operator
    imu: Path | None = None  # recorded band quaternions CSV, replayed instead
    profile: str = "paper"
    sensor_profile: Path | None = None  # a profile file (sim.profile), instead of the named profile
    filter: str = "best"
    scale: float = 1.0
    seed: int = 0
    duration_s: float | None = 20.0  # None: the operator runs until stopped (containers)
    rerun: str = "none"  # spawn | save:FILE | serve | none
    emg_model: Path | None = None
    port: int = 0
    log_dir: Path | None = Path("out/logs")
    impair: Impairment | None = None  # network impairment of the sensor and increment paths
    task: str | None = None  # a task scene and the operator's script for it, instead of a shape
    interface: str = "armband"  # with a task: armband, or haptic (no kinematics or emg needed)
    backend: str = "mujoco"  # the robot's arm: mujoco, or franka (services/robot/backends)
    robot_ip: str | None = (
        None  # franka: the arm's FCI address; None: a franky-sim server per session
    )
    robot_args: tuple[
        str, ...
    ] = ()  # more options of the robot service (--ik, --limits, --start-tcp, ...)
    device: str = "sim"  # sim (the virtual operator), myo (bands: saved assignment) or lsl
    sim_bands: bool = (
        False  # with device myo: the virtual operator wears simulated bands over the local radio
    )
    radio_port: int = 0  # the simulated bands' radio port (0: any free port)
    bands: Path | None = None  # band assignment file (device myo; default the user's)
    calibration: Path | None = (
        None  # the person's band calibration for the kinematics (teleop calibrate)
    )
    ingest_args: tuple[str, ...] = ()  # more ingest options (e.g. the clutch)
    shoulder_rise_m_per_deg: float | None = (
        None  # the kinematics' shoulder model [m/deg]; None: the filter's
    )
    #: The arm the bands are worn on: the virtual operator's (the world's) and, told separately,
    #: the kinematics' and the emg service's.
    arm: str = "right"

    def _arm_args(self) -> list[str]:
        return [] if self.arm == "right" else ["--arm", self.arm]

    @property
    def real_input(self) -> bool:
        """Input from a device the ingest drives (bands, LSL),
        not the virtual operator's own process."""
        return self.device != "sim"

    def path_window_s(self) -> tuple[float, float] | None:
        """The drawn path's first and last instant [s from the operator's start]; None for a
        recording or a task (scored as a whole)."""
        if self.imu is not None or self.task is not None:
            return None
        return PATH_START_S, make_script(ArmModel(), self.shape, self.path).path_end_s

    def _device_specs(self) -> list[ServiceSpec]:
        """The ingest over real input (and, with sim_bands, the simulated bands it reads)."""
        duration = ["--duration", f"{self.duration_s:g}"] if self.duration_s else []
        ingest = ["--source", self.device, *self.ingest_args]
        specs = []
        if self.device == "myo" and self.sim_bands:
            from common.net import free_tcp_port
            from sim.bands import FOREARM_ADDRESS, UPPER_ADDRESS

            endpoint = f"tcp/127.0.0.1:{self.radio_port or free_tcp_port()}"
            ingest += [
                "--radio",
                endpoint,
                "--upper-address",
                UPPER_ADDRESS,
                "--forearm-address",
                FOREARM_ADDRESS,
            ]
            world = [
                "--bands-listen",
                endpoint,
                "--profile",
                self.profile,
                "--seed",
                str(self.seed),
                *duration,
                *self._arm_args(),
            ]
            world += (
                ["--path", str(self.path)] if self.path is not None else ["--shape", self.shape]
            )
            specs.append(ServiceSpec("sim", world, module="sim", restart=False))
        elif self.bands is not None:
            ingest += ["--bands", str(self.bands)]
        return [
            ServiceSpec("ingest", ingest + ([] if specs else duration), restart=bool(specs))
        ] + specs

    def specs_by_name(self, robot_ip: str | None = None) -> dict[str, ServiceSpec]:
        return {s.name: s for s in self.specs(robot_ip)}

    def specs(self, robot_ip: str | None = None) -> list[ServiceSpec]:
        """The processes of one session; ``robot_ip`` overrides ``self.robot_ip``
        (a simulated arm's)."""
        # the bands' publisher: a recording through the ingest, else the simulated operator (sim)
        ingest, operator_module = [], "sim"
        if self.duration_s is not None:
            ingest += ["--duration", f"{self.duration_s:g}"]
        if self.imu is not None and self.task is None:
            ingest += ["--source", "csv", "--imu", str(self.imu)]
            operator_module = None
        else:
            ingest += ["--profile", self.profile, "--seed", str(self.seed), *self._arm_args()]
            if self.sensor_profile is not None:
                ingest += ["--sensor-profile", str(self.sensor_profile)]
            if self.task is not None:
                ingest += [
                    "--task",
                    self.task,
                    "--interface",
                    self.interface,
                    "--scale",
                    f"{self.scale:g}",
                ]
            elif self.path is not None:
                ingest += ["--path", str(self.path)]
            else:
                ingest += ["--shape", self.shape]
        emg = (
            ["--model", str(self.emg_model)]
            if self.emg_model
            else ["--calibrate-stream", DEMO_EMG_CALIBRATION, "--detector", "robust"]
        ) + self._arm_args()
        robot = ["--scene", self.task, "--scene-seed", str(self.seed)] if self.task else []
        if (
            self.task is None
            and self.imu is None
            and self.path is None
            and (self.sim_bands or not self.real_input)
        ):
            robot += ["--start-tcp", ",".join(f"{c:.4f}" for c in shape_start_tcp(self.shape))]
        if self.backend != "mujoco":
            robot += ["--backend", self.backend]
            if (robot_ip := robot_ip or self.robot_ip) is not None:
                robot += ["--robot-ip", robot_ip]
        kinematics = ["--calibration", str(self.calibration)] if self.calibration else []
        kinematics += self._arm_args()
        specs = [
            ServiceSpec("robot", robot + list(self.robot_args)),
            ServiceSpec("sync", ["--filter", self.filter, "--scale", f"{self.scale:g}"]),
        ]
        if not (
            self.task and self.interface == "haptic"
        ):  # the haptic device gives pose and grip itself
            rise = (
                shoulder_rise_m_per_deg(self.filter)
                if self.shoulder_rise_m_per_deg is None
                else self.shoulder_rise_m_per_deg
            )
            kinematics += ["--shoulder-rise-m-per-deg", f"{rise:g}"]
            specs += [ServiceSpec("kinematics", kinematics), ServiceSpec("emg", emg)]
        if self.rerun != "none":
            specs.append(
                ServiceSpec(
                    "viewer",
                    ["--rerun", self.rerun, "--scale", f"{self.scale:g}"],
                    ports=served_ports(self.rerun),
                )
            )
        if self.real_input:
            return specs + self._device_specs()
        # The operator starts once the pipeline is alive
        # (the emg service trains from its first seconds).
        specs.append(
            ServiceSpec(
                "ingest",
                ingest,
                module=operator_module,
                restart=False,
                after=tuple(s.name for s in specs),
            )
        )
        return specs


def served_ports(rerun: str) -> tuple[int, ...]:
    """The TCP ports a viewer given ``--rerun serve:WEB_PORT:GRPC_PORT`` serves
    (none named: none)."""
    kind, _, ports = rerun.partition(":")
    return tuple(int(p) for p in ports.split(":") if p) if kind == "serve" else ()


@dataclass
class StackRun:
    """What a run leaves behind: per session, the tracking result and the probes' data."""

    stack: Stack
    results: dict[str, TrackingResult]
    probes: dict[str, object]
    cpu_percent: dict[str, float]

    @property
    def result(self) -> TrackingResult:
        return next(iter(self.results.values()))


def session_ids(base: str, count: int) -> list[str]:
    return [base] if count == 1 else [f"{base}{i + 1}" for i in range(count)]


def run_stack(
    opts: StackOptions,
    console: Console | None = None,
    sessions: int = 1,
    probe: Callable[[Bus, SessionKeys], object] | None = None,
    until: Callable[[], bool] | None = None,
) -> StackRun:
    """Run every service as a process over one local router until the operators' scripts end
    (or ``until()`` is true, e.g. a task has its verdict).

    With ``sessions`` > 1, that many independent operator/robot pairs share the router, each
    under its own session id. ``probe(bus, keys)`` is attached to each session before start.
    """
    console = console or Console(stderr=True)
    ids = session_ids(opts.session, sessions)
    env = opts.impair.to_env() if opts.impair else None
    with Stack(ids[0], port=opts.port, log_dir=opts.log_dir, env=env) as stack:
        bus = Bus(stack.session, "up")
        window = opts.path_window_s()
        recorders = {sid: TrackRecorder(bus, SessionKeys(sid), window) for sid in ids}
        probes = {sid: probe(bus, SessionKeys(sid)) for sid in ids} if probe else {}
        pipeline, operators = [], []
        for sid in ids:
            robot_ip = opts.robot_ip
            if (
                opts.backend == "franka" and robot_ip is None
            ):  # no arm given: a simulated one for each session
                robot_ip = stack.start_franky_sim(
                    "franky-sim" if sessions == 1 else f"{sid}_franky-sim"
                )
            for spec in opts.specs(robot_ip):
                spec.session = sid
                (operators if spec.name in OPERATORS else pipeline).append(spec)
        with console.status(f"starting {len(pipeline)} services (router {stack.endpoint})"):
            stack.wait_alive([stack.start(spec) for spec in pipeline])
        started = [stack.start(spec) for spec in operators]
        # the run lasts as long as the finite input (a script, a recording), or until Ctrl-C
        operator_ids = [o for o in started if not stack.specs[o].restart] or started
        cpu = CpuMeter(stack)
        start = time.monotonic()
        with Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TimeRemainingColumn(),
            console=console,
            transient=True,
        ) as progress:
            task = progress.add_task(
                f"operator: {opts.task or opts.imu or opts.path or opts.shape}",
                total=opts.duration_s,
            )
            try:
                while any(stack.procs[o].poll() is None for o in operator_ids) and not (
                    until and until()
                ):
                    time.sleep(0.25)
                    stack.watch_once()
                    cpu.sample()
                    progress.update(
                        task, completed=min(opts.duration_s or 0.0, time.monotonic() - start)
                    )
            except KeyboardInterrupt:  # real input runs until Ctrl-C
                console.print("stopping")
        cpu_percent = cpu.read()
        for o in operator_ids:
            if stack.procs[o].poll() not in (
                None,
                0,
                -2,
                130,
            ):  # 130 / SIGINT: the Ctrl-C  # None: still running, stopped early by until()
                raise RuntimeError(
                    f"the operator {o} exited with code {stack.procs[o].returncode}; "
                    f"see the ingest log in {opts.log_dir}"
                )
        time.sleep(0.3)  # let the last robot states arrive
        results = {sid: rec.result(scale=opts.scale) for sid, rec in recorders.items()}
    return StackRun(stack=stack, results=results, probes=probes, cpu_percent=cpu_percent)


class CpuMeter:
    """CPU use of every process of a stack between construction and ``read()`` [% of one core].

    A service is measured from when it is ready (its liveliness token), so the seconds a just
    started process spends importing its libraries (the operator's scipy: ~3 s of CPU) do not
    count as running cost; the router from construction. ``sample()`` (called while the stack
    runs) keeps each process's latest CPU time, so a process that exits before ``read()`` (the
    operator, at the end of its script) is still counted, over the time it ran.
    """

    def __init__(self, stack: Stack):
        self._stack = stack
        self._procs: dict[str, psutil.Process] = {}
        self._start: dict[str, tuple[float, float]] = {}  # CPU time [s], monotonic time [s]
        self._last: dict[str, tuple[float, float]] = {}
        for name, popen in stack.procs.items():
            try:
                self._procs[name] = psutil.Process(popen.pid)
            except psutil.Error:
                pass
        self.sample()

    @staticmethod
    def _cpu_s(proc: psutil.Process) -> float:
        t = proc.cpu_times()
        return t.user + t.system

    def sample(self) -> None:
        for name, proc in self._procs.items():
            if name not in self._start and name != "router" and not self._stack.is_alive(name):
                continue  # still starting
            try:
                now = (self._cpu_s(proc), time.monotonic())
            except psutil.Error:  # exited: its last sample stands
                continue
            self._start.setdefault(name, now)
            self._last[name] = now

    def read(self) -> dict[str, float]:
        self.sample()
        out = {}
        for name, (cpu0, t0) in self._start.items():
            cpu1, t1 = self._last[name]
            out[name] = 100.0 * (cpu1 - cpu0) / (t1 - t0) if t1 > t0 else float("nan")
        return out


def tracking_table(title: str, results: dict[str, TrackingResult]) -> Table:
    """Table I's form: per shape, S_RMSE and S_MAE per axis [m]; then the orientation RMSE, the
    motion-to-motion delay and the time not following."""
    return metrics_table(title, {name: res.metrics() for name, res in results.items()})


def metrics_table(title: str, metrics: dict[str, dict]) -> Table:
    """:func:`tracking_table` of per-shape metrics (``TrackingResult.metrics``, or their median)."""
    table = Table(title=title)
    table.add_column("axis")
    for name in metrics:
        table.add_column(f"{name} S_RMSE [m]", justify="right")
        table.add_column(f"{name} S_MAE [m]", justify="right")
    for axis in AXES:
        row = [axis.upper()]
        for m in metrics.values():
            row += [f"{m[axis]['rmse_m']:.4f}", f"{m[axis]['mae_m']:.4f}"]
        table.add_row(*row)
    for key, label, fmt in (
        ("orientation_rmse_deg", "orientation RMSE [deg]", "{:.2f}"),
        ("motion_delay_ms", "motion-to-motion delay [ms]", "{:.0f}"),
        ("not_following_s", "not following [s]", "{:.2f}"),
    ):
        row = [label]
        for m in metrics.values():
            row += [fmt.format(m[key]), ""]
        table.add_row(*row)
    return table
