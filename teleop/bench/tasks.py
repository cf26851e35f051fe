"""``teleop bench tasks``: the paper's Table II (success rate and mean ± sd completion time per task
and interface), with the paper's filter and the best one.

``--operator closed-loop`` (the default) is a person in the loop (``sim.human``): they see the
scene late and noisily, reach in submovements through their own belief of the mapping, correct,
squeeze with real recorded EMG, and, on the haptic device, index when its workspace ends. A
person needs the robot's feedback, so these trials run the services' logic in virtual time
(``teleop.bench.task_chain``), several at once with ``--jobs``. ``--operator scripted`` is the
previous open-loop plan (regression tests only), which runs through the processes:

A trial is one run of the stack (``teleop.up.run_stack``: router, robot with the task's scene,
sync, and for the armbands kinematics and emg, each its own process) with the operator's
``--task`` script, seeded by the trial number: objects, reaction delays, sensor noise and tremor
all vary with it. The robot's TaskState decides success and the completion time (engage to
success, simulation time); a trial that never reports a verdict is a failure. Mean times are over
the successful trials (as the paper's averages of completed tasks). Every trial also checks that
no arm joint ever left its position limits (RobotState at 100 Hz).

On a shared, overloaded host a process can be starved for a second or more; the operator's data
then arrive in a burst and the robot cuts a corner that no sensor or network made it cut. A trial
during which the ingest published more than HOST_STALL_MS late (from its first sample: a starved
calibration spoils a trial as much), or no RobotState came for that long while the task ran, is
repeated (at most HOST_STALL_RETRIES times; the JSON counts the
repeats per task and interface as ``repeated_for_host_stalls``).

``--direct`` runs the same operator and robot without the processes and sensors: the operator's
true pose mapped ideally to the target (``run_direct``), in a few seconds per trial; the gap to
the pipeline's numbers is what the sensing, filtering and transport cost.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.bus import Bus
from common.cli import ImpairOpt, parse_impair
from common.task_layout import TASKS, TIME_LIMIT_S, layout
from schemas.keys import SessionKeys
from schemas.messages import RobotState, ServiceStats, TaskOutcome, TaskState
from services.robot import Goal, RobotCore, make_monitor, scene
from sim.haptic import HAPTIC_SCALE, HapticOperator
from sim.script import ENGAGE_TIMES_S
from sim.task_operator import armband_script, make_plan
from sim.virtual import VirtualOperator
from teleop.bench.options import ProfileOpt, SensorProfileFileOpt, check_profile
from teleop.bench.task_chain import joint_limits, joint_margin, run_closed_loop
from teleop.up import StackOptions, run_stack

INTERFACES = ("armband", "haptic")
#: Mapping scale of each interface (the paper's 100x for the haptic device).
SCALES = {"armband": 1.0, "haptic": HAPTIC_SCALE}
#: Direct runs: the emg service's decision delay the operator's grip waits for [s].
DIRECT_EMG_DELAY_S = 0.3
#: Operator script of a trial: until engage, the task's time limit, a second to report [s].
TRIAL_DURATION_S = ENGAGE_TIMES_S[0] + TIME_LIMIT_S + 1.0
#: A trial during which the host stopped a process this long could not run in real time (the
#: ingest publishing that late, or no RobotState for that long) [ms]; it is repeated, at most
#: HOST_STALL_RETRIES times. (The simulated Bluetooth delay is at most 40 ms.)
HOST_STALL_MS = 200.0
HOST_STALL_RETRIES = 2


OPERATORS = ("closed-loop", "scripted")
#: Failure kinds (teleop.bench.task_chain.classify).
FAILURES = ("missed_grasp", "drop", "collision", "tilt", "timeout")
#: The paper's Table II (armbands, Omega.7): average time [s], success rate.
PAPER_TABLE_II = {
    "free_motion": {"armband": (11.3, 0.93), "haptic": (10.4, 0.84)},
    "handover": {"armband": (16.6, 0.89), "haptic": (17.9, 0.85)},
    "pick_and_place": {"armband": (20.8, 0.82), "haptic": (19.4, 0.83)},
}


@dataclass
class TrialResult:
    task: str
    interface: str
    seed: int
    success: bool
    completion_time_s: float | None  # engage to the verdict [s]; None without one
    detail: str
    joint_limit_margin_rad: (
        float  # smallest distance of any arm joint to its limits (< 0: exceeded)
    )
    wall_s: float
    host_stall_ms: float = 0.0  # longest stall of the ingest or robot process (processes only)
    retries: int = 0  # earlier attempts discarded for a host stall
    filter: str = "best"
    failure: str | None = None  # a FAILURES kind (closed loop); None on success or unknown
    grasp_attempts: int = 0
    indexings: int = 0
    submovements: int = 0


def closed_loop_trial(
    task: str,
    interface: str,
    seed: int,
    filter: str,
    profile: str = "paper",
    plot_dir: str | None = None,
) -> TrialResult:
    """One closed-loop trial (teleop.bench.task_chain);
    draws its path when ``plot_dir`` is given."""
    r = run_closed_loop(task, interface, seed, filter, profile)
    if plot_dir is not None:
        plot_task_trial(
            task,
            seed,
            r.trace,
            f"{task}, {interface}, filter {filter}, seed {seed}: "
            f"{'success' if r.success else r.failure} ({r.detail})",
            Path(plot_dir) / f"tasks-{task}-{interface}-{filter}-{seed}.png",
        )
    return TrialResult(
        task,
        interface,
        seed,
        r.success,
        r.completion_time_s,
        r.detail,
        r.joint_limit_margin_rad,
        r.wall_s,
        filter=filter,
        failure=r.failure,
        grasp_attempts=r.grasp_attempts,
        indexings=r.indexings,
        submovements=r.submovements,
    )


def _closed_loop_star(args) -> TrialResult:
    return closed_loop_trial(*args)


# -- without processes --------------------------------------------------------------------------
def run_direct(
    task: str,
    interface: str,
    seed: int,
    profile: str = "paper",
    plan=None,
    time_limit_s: float = TIME_LIMIT_S,
) -> TrialResult:
    """One trial with the operator's true pose as the target: p_R = p_R0 + k·(p(t) − p(t_e)),
    Q_R = Q(t) Q(t_e)⁻¹ Q_R0 from the engage at t_e (the sync's mapping, unfiltered), at 1 kHz
    into the robot core with the task's scene and detector. ``plan`` overrides the operator's
    (tests script failures with it)."""
    wall = time.monotonic()
    scene_fn, task_layout = scene(task, seed)
    core = RobotCore(scene=scene_fn)
    monitor = make_monitor(core.sim.model, task_layout, time_limit_s=time_limit_s)
    plan = plan or make_plan(task, seed)
    scale = SCALES[interface]
    dt = core.sim.model.opt.timestep
    t = ENGAGE_TIMES_S[0] + np.arange(int((time_limit_s + 1.0) / dt)) * dt
    if interface == "armband":
        script = armband_script(ArmModel(), plan, scale)
        position, _, quaternion = VirtualOperator(script, profile, seed).true_pose(t)
        closed = script.grip_intent(t - DIRECT_EMG_DELAY_S)
    else:
        device = HapticOperator(plan, scale, seed)
        position, quaternion = device.stylus_pose(t)
        closed = device.button(t)
    p_r0, q_r0 = core.sim.tcp_position, core.sim.tcp_quaternion
    targets = p_r0 + scale * (position - position[0])
    turn = (
        Rotation.from_quat(quaternion, scalar_first=True)
        * Rotation.from_quat(quaternion[0], scalar_first=True).inv()
    )
    rotations = (turn * Rotation.from_quat(q_r0, scalar_first=True)).as_matrix()
    lower, upper = joint_limits()
    margin = np.inf
    progress = None
    data = core.sim.data
    steps_per_update = int(round(0.01 / dt))
    for i in range(len(t)):
        now = i * dt
        core.accept(Goal(targets[i], rotations[i], bool(closed[i]), True, i + 1, now))
        core.tick(now)
        monitor.step(data)
        margin = min(margin, joint_margin(core.sim.q_arm, lower, upper))
        if i % steps_per_update == 0:
            progress = monitor.update(data, engaged=True)
            if progress.final:
                break
    success = progress is not None and progress.outcome is TaskOutcome.SUCCESS
    return TrialResult(
        task,
        interface,
        seed,
        success,
        progress.completion_time_s if progress else None,
        progress.detail if progress else "no verdict",
        margin,
        time.monotonic() - wall,
    )


# -- summary ------------------------------------------------------------------------------------
def summarise(results: list[TrialResult]) -> dict:
    """``{"tasks": {task: {interface: {success_rate, mean_time_s, time_sd_s, trials, failures,
    repeated_for_host_stalls}}}}``: mean and sd over the successful trials (as the paper's averages
    of completed tasks), failures by kind."""
    out: dict = {"tasks": {}}
    for task in TASKS:
        for interface in INTERFACES:
            trials = [r for r in results if r.task == task and r.interface == interface]
            if not trials:
                continue
            times = [r.completion_time_s for r in trials if r.success]
            failures = {kind: sum(r.failure == kind for r in trials) for kind in FAILURES}
            failures["other"] = sum(not r.success and r.failure not in FAILURES for r in trials)
            out["tasks"].setdefault(task, {})[interface] = {
                "success_rate": sum(r.success for r in trials) / len(trials),
                "mean_time_s": float(np.mean(times)) if times else None,
                "time_sd_s": float(np.std(times, ddof=1)) if len(times) > 1 else None,
                "trials": len(trials),
                "failures": {k: v for k, v in failures.items() if v},
                "repeated_for_host_stalls": sum(r.retries for r in trials),
            }
    return out


def summarise_filters(results: list[TrialResult]) -> dict:
    """``summarise`` of the best filter's trials (else of the only filter's) as ``tasks``, and of
    each filter's under ``by_filter``."""
    filters = sorted({r.filter for r in results})
    by_filter = {f: summarise([r for r in results if r.filter == f]) for f in filters}
    main = "best" if "best" in by_filter else filters[0]
    return {"tasks": by_filter[main]["tasks"], "filter": main, "by_filter": by_filter}


def _time_cell(s: dict) -> str:
    if s["mean_time_s"] is None:
        return "-"
    return f"{s['mean_time_s']:.1f}" + (
        "" if s["time_sd_s"] is None else f" ± {s['time_sd_s']:.1f}"
    )


def results_table(summary: dict, title: str) -> Table:
    """Table II's form: average time and success rate per task and interface, a row group per
    filter (``summarise_filters``), and the paper's Table II."""
    table = Table(title=title)
    table.add_column("")
    per_filter = summary.get("by_filter", {summary.get("filter", ""): summary})
    columns = sorted(
        {
            (task, interface)
            for s in per_filter.values()
            for task, per in s["tasks"].items()
            for interface in per
        },
        key=lambda c: (TASKS.index(c[0]), INTERFACES.index(c[1])),
    )
    for task, interface in columns:
        table.add_column(f"{task}\n{interface}", justify="right")

    def cell(s: dict, task: str, interface: str, fn) -> str:
        stats = s["tasks"].get(task, {}).get(interface)
        return fn(stats) if stats else ""

    rows = {
        "Average time (s)": _time_cell,
        "Success rate": lambda s: f"{s['success_rate']:.0%}",
        "Trials": lambda s: str(s["trials"]),
        "Failures": lambda s: ", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "-",
    }
    for name, s in per_filter.items():
        for label, fn in rows.items():
            table.add_row(
                f"{label}, filter {name}" if name else label,
                *(cell(s, t, i, fn) for t, i in columns),
            )
        table.add_section()
    table.add_row(
        "Paper Table II: time (s)", *(f"{PAPER_TABLE_II[t][i][0]:.1f}" for t, i in columns)
    )
    table.add_row(
        "Paper Table II: success", *(f"{PAPER_TABLE_II[t][i][1]:.0%}" for t, i in columns)
    )
    return table


def plot_task_trial(task: str, seed: int, trace, title: str, path: Path) -> Path:
    """The TCP's path over the scene (top view and side view, robot base frame) with the start of
    every submovement marked (colour: primary, correction, via, index) and the grip changes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scene = layout(task, seed)
    t = np.array(trace.t_s)
    tcp = np.array(trace.tcp_m)
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    colours = {
        "primary": "tab:blue",
        "correction": "tab:orange",
        "via": "tab:green",
        "index": "tab:red",
    }
    for ax, (i, j, names) in zip(axes, ((1, 0, ("y [m]", "x [m]")), (1, 2, ("y [m]", "z [m]")))):
        ax.plot(tcp[:, i], tcp[:, j], color="0.3", lw=1.0, label="TCP")
        for kind, colour in colours.items():
            starts = [s.start_s for s in trace.strokes if s.kind == kind]
            if starts:
                at = tcp[np.clip(np.searchsorted(t, starts), 0, len(t) - 1)]
                ax.scatter(
                    at[:, i],
                    at[:, j],
                    s=18,
                    color=colour,
                    label=f"{kind} submovement start",
                    zorder=3,
                )
        for at_s, squeeze in trace.grip_changes:
            p = tcp[min(np.searchsorted(t, at_s), len(t) - 1)]
            ax.scatter(p[i], p[j], marker="v" if squeeze else "^", s=60, color="k", zorder=4)
        _draw_scene(ax, scene, i, j)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        if i == 1 and j == 0:
            ax.invert_xaxis()  # the operator's view from behind the robot: +y (left) on the left
    axes[0].legend(loc="best", fontsize=7)
    fig.suptitle(title + "  (▼ squeeze, ▲ relax)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _draw_scene(ax, scene, i: int, j: int) -> None:
    """The scene's objects projected on axes (i, j): walls and zones as rectangles,
    points as rings."""
    from matplotlib.patches import Circle, Rectangle

    def box(b, colour, fill):
        c, h = b.center_m, b.half_size_m  # (yaw ignored: the projection of a box's extent)
        ax.add_patch(
            Rectangle(
                (c[i] - h[i], c[j] - h[j]),
                2 * h[i],
                2 * h[j],
                color=colour,
                alpha=0.35 if fill else 1,
                fill=fill,
            )
        )

    def ring(p, r, colour):
        ax.add_patch(Circle((p[i], p[j]), r, color=colour, fill=False, lw=1.5))

    if hasattr(scene, "obstacles"):
        for wall in scene.obstacles:
            box(wall, "tab:blue", True)
        for p in scene.waypoints_m:
            ring(p, scene.waypoint_radius_m, "tab:green")
    if hasattr(scene, "cube"):
        ring(scene.cube.position_m, scene.cube.edge_m / 2, "tab:red")
    if hasattr(scene, "zone"):
        box(scene.zone, "tab:green", False)
        box(scene.palm, "tan", True)
    if hasattr(scene, "target_m"):
        ring(scene.target_m, scene.tolerance_m, "tab:green")


# -- through the processes ----------------------------------------------------------------------
class TaskProbe:
    """The robot's TaskState and the joint margin of every RobotState of one session
    (zenoh threads)."""

    #: After the verdict, how long to keep listening (the last RobotStates) [s].
    LINGER_S = 0.3

    def __init__(self, bus: Bus, keys: SessionKeys):
        self.lower, self.upper = joint_limits()
        self._lock = threading.Lock()
        self.state: TaskState | None = None
        self.margin = np.inf
        # longest ingest publish lateness before the verdict, or RobotState gap while running [ms]
        self.stall_ms = 0.0
        self._last_state_ns: int | None = None
        self._running = False  # engaged, no verdict yet
        self._final_at: float | None = None
        bus.subscribe(keys.task, TaskState, self._on_task)
        bus.subscribe(keys.robot_state, RobotState, self._on_state)
        bus.subscribe(keys.stats("ingest"), ServiceStats, self._on_ingest_stats)

    def _on_task(self, msg: TaskState, _key: str) -> None:
        with self._lock:
            self.state = msg
            self._running = msg.outcome is TaskOutcome.RUNNING
            if msg.outcome in (TaskOutcome.SUCCESS, TaskOutcome.FAILURE) and self._final_at is None:
                self._final_at = time.monotonic()

    def _on_state(self, msg: RobotState, _key: str) -> None:
        margin = joint_margin(np.array(msg.joint_positions_rad[:7]), self.lower, self.upper)
        with self._lock:
            self.margin = min(self.margin, margin)
            if self._last_state_ns is not None and self._running:
                self.stall_ms = max(self.stall_ms, (msg.measured_ts_ns - self._last_state_ns) / 1e6)
            self._last_state_ns = msg.measured_ts_ns

    def _on_ingest_stats(self, msg: ServiceStats, _key: str) -> None:
        late_us = msg.timings_us.get("publish_lateness", {}).get("max", 0.0)
        with self._lock:
            # from the operator's first sample on: a starved
            # calibration or engage spoils the trial too
            if self._final_at is None:
                self.stall_ms = max(self.stall_ms, late_us / 1e3)

    def finished(self) -> bool:
        with self._lock:
            return self._final_at is not None and time.monotonic() - self._final_at > self.LINGER_S


def _rerun_target(rerun: str, task: str, interface: str, seed: int, many: bool) -> str:
    """``save:FILE`` gets the trial's name in FILE when several trials are saved."""
    if not (many and rerun.startswith("save:")):
        return rerun
    path = Path(rerun.split(":", 1)[1])
    suffix = path.suffix or ".rrd"
    return f"save:{path.with_name(f'{path.stem}-{task}-{interface}-{seed}{suffix}')}"


def run_trial(
    task: str,
    interface: str,
    seed: int,
    console: Console,
    profile: str = "paper",
    filter: str = "best",
    rerun: str = "none",
    log_dir: Path | None = None,
    impair=None,
    sensor_profile: Path | None = None,
) -> TrialResult:
    """One trial through every process; stops as soon as the robot reports its verdict."""
    wall = time.monotonic()
    opts = StackOptions(
        session="tasks",
        task=task,
        interface=interface,
        scale=SCALES[interface],
        seed=seed,
        profile=profile,
        sensor_profile=sensor_profile,
        filter=filter,
        duration_s=TRIAL_DURATION_S,
        rerun=rerun,
        log_dir=log_dir,
        impair=impair,
    )
    probes: list[TaskProbe] = []

    def attach(bus: Bus, keys: SessionKeys) -> TaskProbe:
        probes.append(TaskProbe(bus, keys))
        return probes[-1]

    try:
        run_stack(
            opts, console=console, probe=attach, until=lambda: bool(probes) and probes[0].finished()
        )
    except (
        RuntimeError,
        TimeoutError,
        ValueError,
    ) as exc:  # a broken run is a failed trial, with why
        console.print(f"  [red]trial error[/red]: {exc}")
        if (
            not probes
        ):  # the stack did not even start (router or services too slow): the host's fault
            return TrialResult(
                task,
                interface,
                seed,
                False,
                None,
                f"the stack did not start: {exc}",
                np.inf,
                time.monotonic() - wall,
                host_stall_ms=np.inf,
            )
    probe = probes[0]
    state = probe.state
    success = state is not None and state.outcome is TaskOutcome.SUCCESS
    final = state is not None and state.outcome in (TaskOutcome.SUCCESS, TaskOutcome.FAILURE)
    detail = (
        state.detail
        if final
        else f"no verdict ({state.outcome.value if state else 'no task state'})"
    )
    return TrialResult(
        task,
        interface,
        seed,
        success,
        state.completion_time_s if final else None,
        detail,
        float(probe.margin),
        time.monotonic() - wall,
        probe.stall_ms,
    )


# -- the command --------------------------------------------------------------------------------
def _scripted_trial(
    name: str,
    kind: str,
    trial_seed: int,
    filter: str,
    console: Console,
    direct: bool,
    profile: str,
    rerun: str,
    many: bool,
    log_dir: Path,
    impair,
) -> TrialResult:
    """One scripted trial: direct, or through the processes with the host-stall retries."""
    if direct:
        return run_direct(name, kind, trial_seed, profile)
    for attempt in range(HOST_STALL_RETRIES + 1):
        result = run_trial(
            name,
            kind,
            trial_seed,
            console,
            profile,
            filter,
            _rerun_target(rerun, name, kind, trial_seed, many),
            log_dir / f"{name}-{kind}-{trial_seed}-{attempt}",
            parse_impair(impair),
        )
        result.retries, result.filter = attempt, filter
        if result.host_stall_ms <= HOST_STALL_MS:
            break
        console.print(
            f"  [yellow]host stall of {result.host_stall_ms:.0f} ms[/yellow] "
            f"({'repeating the trial' if attempt < HOST_STALL_RETRIES else 'kept'}): "
            f"{'success' if result.success else result.detail}"
        )
    return result


def tasks(
    task: Annotated[str, typer.Option(help=f"{', '.join(TASKS)} or all.")] = "all",
    interface: Annotated[str, typer.Option(help="armband, haptic or all.")] = "all",
    trials: Annotated[
        int,
        typer.Option(help="Trials per task, interface and filter (seeds seed .. seed+trials-1)."),
    ] = 30,
    seed: Annotated[int, typer.Option(help="Seed of the first trial.")] = 0,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
    operator: Annotated[
        str,
        typer.Option(
            help="closed-loop (a person who sees the robot; virtual time) or scripted "
            "(the open-loop plan through the processes; regression tests only)."
        ),
    ] = "closed-loop",
    direct: Annotated[
        bool,
        typer.Option(
            help="Scripted only: without processes or "
            "sensors, the operator's true pose as the target."
        ),
    ] = False,
    profile: ProfileOpt = "paper",
    sensor_profile: SensorProfileFileOpt = None,
    filter: Annotated[
        str,
        typer.Option(
            "--filter",
            help="Sync filter: paper, best or both (the "
            "haptic device's best is tuned for the stylus).",
        ),
    ] = "both",
    jobs: Annotated[int, typer.Option(help="Closed loop: trials run at once (processes).")] = 1,
    plot: Annotated[
        Path | None,
        typer.Option(
            help="Closed loop: draw the first trial of each task and interface here (PNG)."
        ),
    ] = None,
    rerun: Annotated[
        str, typer.Option(help="none, or save:FILE.rrd (one recording per trial when several).")
    ] = "none",
    trials_out: Annotated[
        Path | None,
        typer.Option("--trials-out", help="Also write every trial's result (JSON lines) here."),
    ] = None,
    impair: ImpairOpt = None,
    log_dir: Annotated[Path, typer.Option(help="Per-process logs, one folder per trial.")] = Path(
        "out/bench-tasks"
    ),
    from_trials: Annotated[
        Path | None,
        typer.Option(
            "--from-trials",
            help="Run nothing: the table (or --json) of the trials in this --trials-out file.",
        ),
    ] = None,
) -> None:
    """Table II: success rate and mean ± sd completion time per task, interface and filter."""
    if from_trials is not None:
        rows = [
            TrialResult(**json.loads(line))
            for line in from_trials.read_text().splitlines()
            if line.strip()
        ]
        summary = summarise_filters(rows)
        if json_out:
            print(json.dumps(summary, indent=2))
        else:
            Console().print(
                results_table(
                    summary, f"Tasks (Table II form): {len(rows)} trials from {from_trials}"
                )
            )
        return
    task_names = TASKS if task == "all" else (task,)
    interfaces = INTERFACES if interface == "all" else (interface,)
    filters = (
        ("best",) if direct else ("paper", "best") if filter == "both" else (filter,)
    )  # direct: no filter
    if not set(task_names) <= set(TASKS):
        raise typer.BadParameter(
            f"unknown task {task!r}; choose from {', '.join(TASKS)} or all", param_hint="--task"
        )
    if not set(interfaces) <= set(INTERFACES):
        raise typer.BadParameter(
            f"unknown interface {interface!r}; choose armband, haptic or all",
            param_hint="--interface",
        )
    if not set(filters) <= {"paper", "best"}:
        raise typer.BadParameter(
            f"unknown filter {filter!r}; choose paper, best or both", param_hint="--filter"
        )
    if operator not in OPERATORS:
        raise typer.BadParameter(
            f"unknown operator {operator!r}; choose {' or '.join(OPERATORS)}",
            param_hint="--operator",
        )
    if trials < 1 or jobs < 1:
        raise typer.BadParameter("--trials and --jobs must be >= 1")
    closed_loop = operator == "closed-loop"
    if closed_loop and (direct or rerun != "none"):
        raise typer.BadParameter(
            "--direct and --rerun are for --operator scripted", param_hint="--operator"
        )
    if rerun != "none" and (direct or not rerun.startswith("save:")):
        raise typer.BadParameter("only save:FILE, and not with --direct", param_hint="--rerun")
    check_profile(
        profile, sensor_profile
    )  # the trials take the profile by name: a file's values are checked, not yet used
    console = Console(stderr=True)
    # seed by seed, so that a run cut short has as many trials of every task, interface and filter
    cells = [
        (name, kind, f, trial_seed)
        for trial_seed in range(seed, seed + trials)
        for name in task_names
        for kind in interfaces
        for f in filters
    ]
    many = len(cells) > 1
    results = []
    started = time.monotonic()

    def report(result: TrialResult) -> None:
        results.append(result)
        verdict = (
            "[green]success[/green]"
            if result.success
            else f"[red]failure[/red] ({result.failure or '?'})"
        )
        when = "" if result.completion_time_s is None else f" at {result.completion_time_s:.1f} s"
        console.print(
            f"{result.task} {result.interface} [{result.filter}] seed "
            f"{result.seed}: {verdict}{when} ({result.detail}); joint "
            f"margin {result.joint_limit_margin_rad:.3f} rad; longest "
            f"stall {result.host_stall_ms:.0f} ms; {result.wall_s:.0f} s"
        )
        if trials_out is not None:
            trials_out.parent.mkdir(parents=True, exist_ok=True)
            with trials_out.open("a") as f:
                f.write(json.dumps(asdict(result)) + "\n")

    if closed_loop:
        drawn = set()
        args = []
        for name, kind, f, trial_seed in cells:
            draw = plot is not None and (name, kind, f) not in drawn
            drawn.add((name, kind, f))
            args.append((name, kind, trial_seed, f, profile, str(plot) if draw else None))
        if jobs == 1:
            for a in args:
                report(closed_loop_trial(*a))
        else:
            import multiprocessing

            with multiprocessing.get_context("spawn").Pool(jobs) as pool:
                for result in pool.imap_unordered(_closed_loop_star, args):
                    report(result)
    else:
        for name, kind, f, trial_seed in cells:
            report(
                _scripted_trial(
                    name,
                    kind,
                    trial_seed,
                    f,
                    console,
                    direct,
                    profile,
                    rerun,
                    many,
                    log_dir,
                    impair,
                )
            )
    console.print(f"{len(results)} trials in {time.monotonic() - started:.0f} s")
    exceeded = [r for r in results if r.joint_limit_margin_rad < 0]
    if exceeded:
        console.print(f"[red]{len(exceeded)} trials exceeded a joint limit[/red]")
    summary = summarise_filters(results)
    if json_out:
        print(json.dumps(summary, indent=2))
    else:
        mode = (
            "closed-loop operator, virtual time"
            if closed_loop
            else "scripted, direct (no processes, ideal sensing)"
            if direct
            else "scripted, processes"
        )
        Console().print(results_table(summary, f"Tasks (Table II form): {mode}, profile {profile}"))
