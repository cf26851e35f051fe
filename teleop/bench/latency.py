"""``teleop bench latency``: how late and how unevenly the robot follows, on the real processes.

Every message carries the source timestamp of the sensor sample it derives from and its publish
time; the robot state also says when the robot loop first commanded a target of a given source.
A probe on the bus matches them up per source sample:

- ``sensor_to_host``: the band sampled it → ingest published it (simulated Bluetooth delay);
- ``ingest_to_kinematics``: forearm ImuSample published → ArmIncrement published; it is the sum of
  - ``pairing_wait``: forearm sample published → the host has what eq. (2) needs to pair it (the
    upper-arm sample at or after it, or the forearm stream one pair-wait period further, see
    services/kinematics/pairing.py): the other band's simulated Bluetooth delay, not our software;
  - ``kinematics``: the pair complete → ArmIncrement published;
- ``kinematics_to_sync``: ArmIncrement published → first RobotTarget of that source published;
- ``sync_to_robot``: that RobotTarget published → robot loop first commanded it;
- ``ingest_to_emg``: an EmgFrame published → the GripState decided at its newest sample published
  (the frames that end a hop of the emg service's window);
- ``emg_to_robot``: a GripState that flips the decision published → the first target carrying it;
- ``e2e``: the host has the pair (as ``pairing_wait``) → robot loop first commanded it: our
  software path; ``e2e_from_forearm_ms`` starts at the forearm sample's publish time instead.

The deliberate filter delay (the smoothing's lag) is reported apart: it is the lag that best
aligns the robot's path with the operator's, minus the transport delays above.

The loops' figures and the IK and tick timings come from the services' ~1 s reports of the
seconds while the robot follows the operator, from the engage to the operator's last sample: the
start-up before (services and the operator's process importing, the emg model training) and the
teardown after are no teleoperation. Their p99s are of all ticks of those seconds (the reports'
histograms added up), the worst second's beside them. ``--plot`` shows every second, that span
shaded.

Beside the stack, ``loops.reference_cpu<N>`` are bare loops, one pinned to each CPU (the same
RateLoop, SCHED_FIFO just above the services' loops, ticking between theirs, no work;
:mod:`teleop.bench.reference_loop`) over the same seconds: the jitter and overruns that the host
itself costs a loop on that CPU.
Each loop of each session counts its ``bad_seconds`` (judged seconds with jitter p99 above the
goal) and of those the ``bad_seconds_host``: those in which some CPU's bare loop had a bad second
too, overlapping it (the reports' seconds are not aligned: a bare loop's second that overlaps);
likewise ``overruns_host``, its overruns in seconds in which a bare loop overran too.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from common.cli import BackendOpt, ImpairOpt, PollIdleOpt, RobotIpOpt, parse_impair
from teleop.bench.latency_probe import LatencyProbe
from teleop.bench.loop_reports import ReferenceLoop, count_bad_seconds, second_within
from teleop.bench.options import ProfileOpt, SensorProfileFileOpt, check_profile
from teleop.bench.plots import plot_latency
from teleop.idle_poll import idle_polling
from teleop.tracking import TrackingResult
from teleop.up import StackOptions, check_backend, run_stack

#: ``loops.reference_cpu<N>``: the bare loop pinned to CPU N.
REFERENCE_PREFIX = "reference_cpu"
#: Bare reference loops at most (one per CPU the bench may use, the lowest-numbered first).
MAX_REFERENCE_LOOPS = 8


def host_cpu_ticks() -> list[int] | None:
    """The machine's CPU time counters (/proc/stat: user nice system idle iowait irq softirq
    steal ...), or None where there is no /proc."""
    try:
        with open("/proc/stat") as f:
            return [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def host_usage(
    before: list[int], after: list[int], idle_poll_cpu_s: float | None = None
) -> dict[str, float]:
    """How busy the whole machine was between two :func:`host_cpu_ticks` [% of all cores]:
    every process (other users' too), and the time the hypervisor gave to other guests
    (steal), which no scheduling inside this machine can win back. With ``idle_poll_cpu_s``
    (the CPU time of :class:`teleop.idle_poll.IdlePollers` meanwhile [s]) also how busy it was
    without them."""
    d = [b - a for a, b in zip(before, after)]
    total = sum(d[:8]) or 1
    usage = {
        "busy_percent": 100.0 * (d[0] + d[1] + d[2] + d[5] + d[6]) / total,
        "steal_percent": 100.0 * d[7] / total,
    }
    if idle_poll_cpu_s is not None:
        polled = 100.0 * idle_poll_cpu_s * os.sysconf("SC_CLK_TCK") / total
        usage["busy_percent_without_idle_poll"] = max(0.0, usage["busy_percent"] - polled)
    return usage


def tracking_lag_ms(result: TrackingResult, max_lag_ms: float = 400.0) -> float:
    """The delay τ that best aligns T_R(t) with T_H(t − τ), by least squares on a 1 ms grid."""
    t = result.t_s
    best, best_err = 0.0, np.inf
    for lag in np.arange(0.0, max_lag_ms + 1e-9, 1.0):
        shifted = np.column_stack(
            [np.interp(t - lag / 1e3, t, result.human_m[:, i]) for i in range(3)]
        )
        ok = t - lag / 1e3 >= t[0]
        err = float(np.mean(np.sum((shifted[ok] - result.robot_m[ok]) ** 2, axis=1)))
        if err < best_err:
            best, best_err = lag, err
    return best


def _pct(values_ns: np.ndarray) -> dict[str, float]:
    if values_ns.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    ms = values_ns / 1e6
    return {
        "p50": float(np.percentile(ms, 50)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(ms.max()),
        "n": int(ms.size),
    }


def session_report(probe: LatencyProbe, result: TrackingResult) -> dict:
    hops = {name: _pct(v) for name, v in probe.hops_ns().items()}
    lag = tracking_lag_ms(result)
    transport = hops["sensor_to_host"]["p50"] + hops["e2e_from_forearm"]["p50"]
    return {
        "e2e_ms": {k: hops["e2e"][k] for k in ("p50", "p99", "max")},
        "e2e_from_forearm_ms": {k: hops["e2e_from_forearm"][k] for k in ("p50", "p99", "max")},
        "filter_delay_ms": float(max(0.0, lag - transport)),
        "tracking_lag_ms": lag,
        "hops_ms": {
            k: {"p50": v["p50"], "p99": v["p99"], "max": v["max"]}
            for k, v in hops.items()
            if not k.startswith("e2e")
        },
        "loops": {
            "sync": probe.loops("sync", "control"),
            "sync_check": probe.loops("sync", "check"),
            "robot": probe.loops("robot", "robot"),
        },
        "ik_us": probe.timing("robot", "ik"),
        "tick_us": {
            "robot": probe.timing("robot", "control_tick"),
            "sync": probe.timing("sync", "control_tick"),
        },
        "kinematics_sample_us": probe.timing(
            "kinematics", "process_sample"
        ),  # part of the kinematics hop
        "emg_decide_us": probe.timing(
            "emg", "decide"
        ),  # features + inference: part of ingest_to_emg
    }


#: The issue's goals on a 2-core machine: (name, what is compared, limit, unit, whether each
#: session is held to it; else it is one figure of the whole run). Loops: each of the sync control
#: loop and the robot loop.
GOALS = (
    ("e2e p99", lambda r: [r["e2e_ms"]["p99"]], 5.0, "ms", True),
    (
        "loop rate off 1 kHz",
        lambda r: [abs(r["loops"][n]["rate_hz"] - 1000.0) / 10.0 for n in ("sync", "robot")],
        1.0,
        "%",
        True,
    ),
    (
        "loop jitter p99",
        lambda r: [r["loops"][n]["jitter_p99_us"] for n in ("sync", "robot")],
        250.0,
        "µs",
        True,
    ),
    (
        "loop overruns",
        lambda r: [r["loops"][n]["overrun_percent"] for n in ("sync", "robot")],
        0.01,
        "%",
        True,
    ),
    ("IK p99", lambda r: [r["ik_us"]["p99"]], 60.0, "µs", True),
    (
        "CPU per session",
        lambda r: [r["cpu_percent_per_session"]],
        100.0,
        "% of a core",
        False,
    ),  # the run's mean
)


def goal_checks(report: dict, per_session: dict[str, dict] | None = None) -> list[dict]:
    """Each goal with the measured value(s) of every session (``per_session``'s reports in order,
    or ``report`` alone; sync then robot for the loops) and whether every one is within the limit;
    a figure the run did not produce (no robot loop stats, no IK timings) is not met."""
    sessions = list(per_session.values()) if per_session else [report]
    checks = []
    for name, measured, limit, unit, each_session in GOALS:
        try:
            values = [
                float(v)
                for session in (sessions if each_session else [report])
                for v in measured(session)
            ]
        except (KeyError, TypeError):
            values = []
        met = bool(values) and all(v <= limit for v in values)  # NaN compares False: not met
        checks.append({"goal": name, "limit": limit, "unit": unit, "measured": values, "met": met})
    return checks


def goal_limit(name: str) -> float:
    """The limit of the goal called ``name`` in :data:`GOALS`."""
    return next(limit for goal, _, limit, *_ in GOALS if goal == name)


def plot_session(
    probe: LatencyProbe, references: dict[int, ReferenceLoop], title: str, path: Path
) -> Path:
    """One session's latency distributions and every second of its loops as a PNG, the judged span
    (:meth:`LatencyProbe.judged_span_ns`) shaded, with the bare reference loops' seconds (by CPU)
    over the same run."""
    hops = {
        name: ns / 1e6
        for name, ns in probe.hops_ns().items()
        if name in ("e2e", "kinematics", "kinematics_to_sync", "sync_to_robot")
    }
    loops = {
        "sync": probe.loop_seconds("sync", "control", judged=False),
        "robot": probe.loop_seconds("robot", "robot", judged=False),
    }
    if loops["robot"]:
        for cpu, reference in references.items():
            loops[f"{REFERENCE_PREFIX}{cpu}"] = reference.seconds(
                (loops["robot"][0][0], loops["robot"][-1][0])
            )
    judged = probe.judged_span_ns()
    start = min((s[0][0] for s in loops.values() if s), default=0)
    per_second = {
        name: (
            np.array([(t - start) / 1e9 for t, _ in s]),
            np.array([r.jitter_p99_us for _, r in s]),
            np.array([r.overruns for _, r in s]),
            np.array([second_within(t, judged) for t, _ in s], dtype=bool),
        )
        for name, s in loops.items()
    }
    judged_s = None if judged is None else ((judged[0] - start) / 1e9, (judged[1] - start) / 1e9)
    return plot_latency(
        hops,
        per_second,
        title,
        path,
        goal_limit("e2e p99"),
        goal_limit("loop jitter p99"),
        judged_s,
    )


def latency(
    duration: Annotated[
        float, typer.Option(help="Length of the operator's script per run [s].")
    ] = 30.0,
    sessions: Annotated[
        int, typer.Option(min=1, max=16, help="Independent operator/robot pairs on one router.")
    ] = 1,
    filter: Annotated[str, typer.Option("--filter", help="Sync filter: paper or best.")] = "best",
    shape: Annotated[str, typer.Option(help="The operator's shape.")] = "circle",
    profile: ProfileOpt = "paper",
    sensor_profile: SensorProfileFileOpt = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
    impair: ImpairOpt = None,
    log_dir: Annotated[Path, typer.Option(help="Per-process logs.")] = Path("out/bench-latency"),
    poll_idle: PollIdleOpt = False,
    plot: Annotated[
        Path | None,
        typer.Option(
            help="Write one PNG per session into this folder: "
            "latency distributions, loop jitter per second."
        ),
    ] = None,
    backend: BackendOpt = "mujoco",
    robot_ip: RobotIpOpt = None,
) -> None:
    """End-to-end and per-hop latency, 1 kHz loop jitter, IK time and CPU per service."""
    check_backend(backend, robot_ip)
    check_profile(profile, sensor_profile)
    opts = StackOptions(
        session="lat",
        shape=shape,
        filter=filter,
        duration_s=duration,
        log_dir=log_dir,
        impair=parse_impair(impair),
        backend=backend,
        robot_ip=robot_ip,
        profile=profile,
        sensor_profile=sensor_profile,
    )
    with idle_polling(poll_idle, Console(stderr=True)) as pollers:
        before = host_cpu_ticks()
        polled_before = pollers.cpu_seconds() if pollers else 0.0
        with contextlib.ExitStack() as stack:
            references = {
                cpu: stack.enter_context(ReferenceLoop(duration + 600.0, cpu))
                for cpu in sorted(os.sched_getaffinity(0))[:MAX_REFERENCE_LOOPS]
            }
            run = run_stack(
                opts, console=Console(stderr=True), sessions=sessions, probe=LatencyProbe
            )
        after = host_cpu_ticks()
        polled_s = pollers.cpu_seconds() - polled_before if pollers else None
    per_session = {sid: session_report(run.probes[sid], run.results[sid]) for sid in run.results}
    first_sid = next(iter(per_session))
    first = per_session[first_sid]
    span = run.probes[first_sid].loop_span_ns("robot", "robot")
    for cpu, reference in references.items():
        first["loops"][f"{REFERENCE_PREFIX}{cpu}"] = reference.summary(span)
    jitter_limit = goal_limit("loop jitter p99")
    for sid, rep in per_session.items():
        probe = run.probes[sid]
        span = probe.judged_span_ns()
        host = [r.seconds(span) for r in references.values()]
        for name, loop in (("sync", "control"), ("robot", "robot")):
            if rep["loops"][name]:
                rep["loops"][name].update(
                    count_bad_seconds(probe.loop_seconds(name, loop), host, jitter_limit)
                )
    services = [v for k, v in run.cpu_percent.items() if k != "router"]
    report = {
        **first,
        "cpu_percent": run.cpu_percent,
        "cpu_percent_per_session": sum(services) / sessions,
        "cpu_percent_per_session_with_router": (sum(services) + run.cpu_percent.get("router", 0.0))
        / sessions,
        "sessions": sessions,
        "backend": backend,
    }
    if before is not None and after is not None:
        report["host"] = host_usage(before, after, polled_s)
    if pollers is not None:
        report["idle_poll"] = pollers.summary()
    report["goals"] = goal_checks(report, per_session)
    if plot is not None:
        report["plots"] = [
            str(
                plot_session(
                    run.probes[sid],
                    references,
                    f"session {sid}{', --poll-idle' if poll_idle else ''}",
                    plot / f"latency_{sid}.png",
                )
            )
            for sid in per_session
        ]
    if sessions > 1:
        report["per_session"] = per_session
    if json_out:
        print(json.dumps(report, indent=2))
        return
    _print_tables(report, per_session)


def _print_tables(report: dict, per_session: dict) -> None:
    console = Console()
    for sid, rep in per_session.items():
        t = Table(title=f"latency [ms], session {sid}")
        for col in ("hop", "p50", "p99", "max"):
            t.add_column(col, justify="right" if col != "hop" else "left")
        t.add_row(
            "e2e (host has the pair → robot command)",
            *(f"{rep['e2e_ms'][k]:.2f}" for k in ("p50", "p99", "max")),
        )
        t.add_row(
            "e2e from the forearm sample",
            *(f"{rep['e2e_from_forearm_ms'][k]:.2f}" for k in ("p50", "p99", "max")),
        )
        for hop, v in rep["hops_ms"].items():
            t.add_row(hop, f"{v['p50']:.2f}", f"{v['p99']:.2f}", f"{v['max']:.2f}")
        t.add_row("filter delay (deliberate)", f"{rep['filter_delay_ms']:.1f}", "", "")
        console.print(t)
        lt = Table(title=f"loops, session {sid}")
        for col in (
            "loop",
            "rate [Hz]",
            "jitter p99 [µs]",
            "worst second",
            "bad s (host's)",
            "overruns (host's)",
            "overruns [%]",
        ):
            lt.add_column(col, justify="right" if col != "loop" else "left")
        for name, v in rep["loops"].items():
            if v:
                label = (
                    f"bare, CPU {name.removeprefix(REFERENCE_PREFIX)}"
                    if name.startswith(REFERENCE_PREFIX)
                    else name
                )
                host = v.get("overruns_host")
                bad = f"{v['bad_seconds']} ({v['bad_seconds_host']})" if "bad_seconds" in v else ""
                lt.add_row(
                    label,
                    f"{v['rate_hz']:.1f}",
                    f"{v['jitter_p99_us']:.0f}",
                    f"{v['jitter_p99_worst_second_us']:.0f}",
                    bad,
                    f"{v['overruns']}" + (f" ({host})" if host is not None else ""),
                    f"{v['overrun_percent']:.3f}",
                )
        console.print(lt)
        if rep["ik_us"]:
            ik = rep["ik_us"]
            console.print(
                f"IK per tick: p50 {ik['p50']:.1f} µs, p99 {ik['p99']:.1f} µs (of "
                f"all ticks; the worst second's {ik['p99_worst_second']:.1f}, the "
                f"median second's {ik['p99_median_second']:.1f})"
            )
        if rep["kinematics_sample_us"]:
            ks = rep["kinematics_sample_us"]
            console.print(
                f"kinematics per IMU sample: p50 {ks['p50']:.0f} µs, p99 {ks['p99']:.0f} µs"
            )
        if rep.get("emg_decide_us"):
            ed = rep["emg_decide_us"]
            console.print(f"emg per decision: p50 {ed['p50']:.0f} µs, p99 {ed['p99']:.0f} µs")
    ct = Table(title=f"CPU [% of one core], {report['sessions']} session(s)")
    ct.add_column("process")
    ct.add_column("cpu", justify="right")
    for name, v in sorted(report["cpu_percent"].items()):
        ct.add_row(name, f"{v:.1f}")
    ct.add_row("per session (all but the router)", f"{report['cpu_percent_per_session']:.1f}")
    if "host" in report:
        ct.add_row(
            "machine busy, all processes [% of all cores]", f"{report['host']['busy_percent']:.1f}"
        )
        if "busy_percent_without_idle_poll" in report["host"]:
            ct.add_row(
                "machine busy without the idle pollers",
                f"{report['host']['busy_percent_without_idle_poll']:.1f}",
            )
        ct.add_row("hypervisor steal [% of all cores]", f"{report['host']['steal_percent']:.1f}")
    console.print(ct)
    gt = Table(title="goals (every session; loops: sync, robot)")
    for col in ("goal", "limit", "measured", ""):
        gt.add_column(col, justify="left" if col == "goal" else "right")
    for check in report["goals"]:
        measured = " / ".join(f"{v:.3g}" for v in check["measured"]) or "-"
        gt.add_row(
            check["goal"],
            f"<= {check['limit']:g} {check['unit']}",
            measured,
            "[green]met[/green]" if check["met"] else "[red]missed[/red]",
        )
    console.print(gt)
    for sid, rep in per_session.items():  # what the bare loops say of the loop goals' misses
        loops = [
            (n, v) for n in ("sync", "robot") if "overruns_host" in (v := rep["loops"].get(n) or {})
        ]
        shared = [
            f"{n}: {v['overruns_host']} of {v['overruns']} overruns, {v['bad_seconds_host']} of "
            f"{v['bad_seconds']} bad seconds"
            for n, v in loops
            if v["overruns"] or v["bad_seconds"]
        ]
        if shared:
            console.print(
                f"shared with a bare loop (the host's), session {sid}: " + "; ".join(shared)
            )
    for png in report.get("plots", []):
        console.print(f"plot: {png}")
