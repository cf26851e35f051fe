"""``teleop status``: the health of a running session at a glance.

Listens to a session's liveliness tokens, every service's ServiceStats (1 Hz), the robot's state
and the grasp decisions, and shows one table: which services are alive, how their loops keep
time, each one's status code, which counters say something went wrong (the counters each service
declares faults: drops, rejects, stale streams), what the robot is doing (its status code) and what
the gripper was told. Live in a terminal, or one report
after ``--once`` seconds (``--json`` for scripts; exit code 1 when no service answered, or when a
service named by ``--expect`` is not alive and reporting).

:class:`StatusBoard` is the pure part (messages in, a report out); the command around it only
subscribes and renders.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Annotated

import typer
import zenoh
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from common.bus import Bus
from common.cli import DEFAULT, SessionOpt
from common.counters import fault_counters as declared_faults
from common.zenoh_args import zenoh_command
from schemas.keys import SessionKeys
from schemas.messages import CounterKind, GripState, RobotState, ServiceStats
from schemas.status import FAULTS, is_fault_status

#: Stats older than this (a service publishes them every second)
#: mean the service is not reporting [s].
STATS_STALE_S = 3.0
#: Robot state older than this: the robot is not reporting (it publishes at 100 Hz) [s].
ROBOT_STALE_S = 0.5


@dataclass
class _Service:
    alive: bool | None = None  # None: no token event seen, only stats
    stats: ServiceStats | None = None
    stats_recv_ns: int = 0


@dataclass
class StatusBoard:
    """What is known about one session, by local receive time [ns]."""

    session: str
    services: dict[str, _Service] = field(default_factory=dict)
    robot: RobotState | None = None
    robot_recv_ns: int = 0
    grip: GripState | None = None
    grip_recv_ns: int = 0

    def __post_init__(self) -> None:
        self._lock = threading.Lock()  # zenoh threads write, the renderer reads

    def on_alive(self, service: str, alive: bool) -> None:
        with self._lock:
            self.services.setdefault(service, _Service()).alive = alive

    def on_stats(self, msg: ServiceStats, now_ns: int) -> None:
        with self._lock:
            entry = self.services.setdefault(msg.service, _Service())
            entry.stats, entry.stats_recv_ns = msg, now_ns

    def on_robot_state(self, msg: RobotState, now_ns: int) -> None:
        with self._lock:
            self.robot, self.robot_recv_ns = msg, now_ns

    def on_grip(self, msg: GripState, now_ns: int) -> None:
        with self._lock:
            self.grip, self.grip_recv_ns = msg, now_ns

    def report(self, now_ns: int) -> dict:
        """A JSON-able snapshot, with ``problems``: one line per thing a person should look at."""
        with self._lock:
            services = {
                name: self._service_report(s, now_ns) for name, s in sorted(self.services.items())
            }
            robot = self._robot_report(now_ns)
            grip = (
                None
                if self.grip is None
                else {
                    "closed": self.grip.closed,
                    "probability": round(self.grip.probability, 3),
                    "age_s": round((now_ns - self.grip_recv_ns) / 1e9, 3),
                }
            )
        problems = (
            []
            if services
            else [
                f"no service of session {self.session!r} seen: is the router reachable (-e) "
                "and the session id right (--session)?"
            ]
        )
        for name, s in services.items():
            if s["alive"] is False:
                problems.append(f"{name}: not alive (its liveliness token is gone)")
            elif (age := s["stats_age_s"]) is None:
                problems.append(f"{name}: alive but no stats yet")
            elif age > STATS_STALE_S:
                problems.append(f"{name}: no stats for {age:.1f} s")
            if s["status_fault"] and name != "robot":  # the robot's: from its RobotState, below
                problems.append(f"{name}: {s['status']}")
            problems += [f"{name}: {k} = {v}" for k, v in s["fault_counters"].items()]
        if robot is not None:
            if robot["age_s"] > ROBOT_STALE_S:
                problems.append(f"robot: no state for {robot['age_s']:.1f} s")
            elif robot["fault"]:
                problems.append(f"robot: {robot['status']}")
        return {
            "session": self.session,
            "services": services,
            "robot": robot,
            "grip": grip,
            "problems": problems,
        }

    @staticmethod
    def _service_report(s: _Service, now_ns: int) -> dict:
        stats = s.stats
        counters = dict(stats.counters) if stats else {}
        kinds = {k: v.value for k, v in stats.counter_kinds.items()} if stats else {}
        status = stats.status if stats else ""
        return {
            "alive": s.alive,
            "stats_age_s": round((now_ns - s.stats_recv_ns) / 1e9, 3) if stats else None,
            "status": status,
            "status_fault": is_fault_status(stats.service, status) if stats else False,
            "loops": {
                name: {
                    "rate_hz": round(loop.rate_hz, 1),
                    "jitter_p99_us": round(loop.jitter_p99_us, 1),
                    "overruns": loop.overruns,
                }
                for name, loop in (stats.loops.items() if stats else ())
            },
            "counters": counters,
            "counter_kinds": kinds,
            "fault_counters": declared_faults(counters, stats.counter_kinds) if stats else {},
        }

    def _robot_report(self, now_ns: int) -> dict | None:
        r = self.robot
        if r is None:
            return None
        return {
            "status": r.status.name,
            "fault": r.status in FAULTS,
            "engaged": r.engaged,
            "gripper_width_m": round(r.gripper_width_m, 4),
            "age_s": round((now_ns - self.robot_recv_ns) / 1e9, 3),
        }


def render(report: dict) -> Group:
    """The report as a rich table of services with the robot and gripper lines above it."""
    lines = []
    robot, grip = report["robot"], report["grip"]
    if robot is None:
        lines.append(Text("robot: no state received", style="yellow"))
    else:
        style = (
            "red"
            if robot["fault"] or robot["age_s"] > ROBOT_STALE_S
            else "green"
            if robot["status"] == "OK"
            else "yellow"
        )
        lines.append(
            Text.assemble(
                "robot: ",
                (robot["status"], style),
                f"  engaged {'yes' if robot['engaged'] else 'no'}"
                f"  gripper {robot['gripper_width_m'] * 1e3:.1f} mm  ({robot['age_s']:.1f} s ago)",
            )
        )
    if grip is None:
        lines.append(Text("grip: no decision received", style="yellow"))
    else:
        lines.append(
            Text(
                f"grip: {'closed' if grip['closed'] else 'open'}  P = {grip['probability']:.2f}"
                f"  ({grip['age_s']:.1f} s ago)"
            )
        )
    table = Table(title=f"session {report['session']}", title_justify="left")
    prefix = SessionKeys(report["session"]).prefix + "/"
    for column in (
        "service",
        "alive",
        "stats",
        "status",
        "loops (rate · jitter p99 · overruns)",
        "counters",
    ):
        table.add_column(column)
    for name, s in report["services"].items():
        alive = (
            Text("no", "red")
            if s["alive"] is False
            else Text("yes", "green")
            if s["alive"]
            else Text("?", "yellow")
        )
        age = s["stats_age_s"]
        stats = (
            Text("none", "red")
            if age is None
            else Text(f"{age:.1f} s", "red" if age > STATS_STALE_S else "")
        )
        loops = "\n".join(
            f"{n} {loop['rate_hz']:.0f} Hz · {loop['jitter_p99_us']:.0f} µs · {loop['overruns']}"
            for n, loop in s["loops"].items()
        )
        counters = Text()
        for k, v in s["counters"].items():
            # Traffic totals (received:<key>) stay in the JSON;
            # per-key drops lose the session prefix.
            if v and not k.startswith("received:"):
                fault = s["counter_kinds"].get(k) == CounterKind.FAULT.value
                counters.append(
                    f"{k.replace(prefix, '')}={v} ", style="bold yellow" if fault else ""
                )
        status = Text(s["status"] or "-", "red" if s["status_fault"] else "")
        table.add_row(name, alive, stats, status, loops, counters)
    problems = Text(
        "\n".join(report["problems"]) or "no problems seen",
        style="yellow" if report["problems"] else "green",
    )
    return Group(*lines, table, problems)


def attach_board(bus: Bus, keys: SessionKeys) -> StatusBoard:
    """A board fed from ``bus`` with the session's stats, robot state and grasp decisions."""
    board = StatusBoard(keys.session)
    bus.subscribe(keys.stats_all, ServiceStats, lambda m, _k: board.on_stats(m, time.time_ns()))
    bus.subscribe(
        keys.robot_state, RobotState, lambda m, _k: board.on_robot_state(m, time.time_ns())
    )
    bus.subscribe(keys.grip, GripState, lambda m, _k: board.on_grip(m, time.time_ns()))
    return board


@contextmanager
def watch_session(zconf: zenoh.Config, session: str) -> Iterator[StatusBoard]:
    """A board fed from a session of its own for as long as the ``with`` lasts: stats, robot
    state, grasp decisions and the services' liveliness tokens (those already declared too)."""
    keys = SessionKeys(session)
    with zenoh.open(zconf) as zs:
        bus = Bus(zs, "status")
        board = attach_board(bus, keys)
        tokens = zs.liveliness().declare_subscriber(
            keys.alive_all,
            lambda s: board.on_alive(
                str(s.key_expr).rsplit("/", 1)[-1], s.kind == zenoh.SampleKind.PUT
            ),
            history=True,
        )
        try:
            yield board
        finally:
            tokens.undeclare()
            bus.close()


def reporting(report: dict, service: str) -> bool:
    """Whether ``service`` is alive (or has no token event yet) and its stats are fresh."""
    s = report["services"].get(service)
    return (
        s is not None
        and s["alive"] is not False
        and s["stats_age_s"] is not None
        and s["stats_age_s"] <= STATS_STALE_S
    )


def fault_counters(report: dict) -> dict[str, int]:
    """Every nonzero fault counter of a report, as ``{"<service>: <counter>": count}``."""
    return {
        f"{name}: {k}": v
        for name, s in report["services"].items()
        for k, v in s["fault_counters"].items()
    }


@zenoh_command
def status(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    once: Annotated[
        float | None,
        typer.Option(
            help="Listen this many seconds, print one report "
            "and exit (code 1 when no service answered)."
        ),
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="With --once: the report as JSON.")
    ] = False,
    expect: Annotated[
        list[str] | None,
        typer.Option(
            help="With --once: exit code 1 unless this service is alive "
            "and reporting (repeatable; a container health check)."
        ),
    ] = None,
) -> None:
    """Health of a running session: services alive, loop timing, fault counters, robot status,
    gripper."""
    for flag, given in (("--json", json_out), ("--expect", expect)):
        if given and once is None:
            raise typer.BadParameter(f"{flag} needs --once SECONDS", param_hint=flag)
    if once is not None and once <= 0:
        raise typer.BadParameter("must be positive", param_hint="--once")
    with watch_session(zconf, session) as board:
        try:
            if once is not None:
                time.sleep(once)
            else:
                with Live(
                    render(board.report(time.time_ns())), refresh_per_second=2, console=Console()
                ) as live:
                    while True:
                        time.sleep(0.5)
                        live.update(render(board.report(time.time_ns())))
        except KeyboardInterrupt:
            return
        report = board.report(time.time_ns())
    if json_out:
        print(json.dumps(report, indent=2))
    else:
        Console().print(render(report))
    if not report["services"]:
        Console(stderr=True).print(f"no service of session {session!r} answered within {once:g} s")
        raise typer.Exit(1)
    if unhealthy := [name for name in expect or () if not reporting(report, name)]:
        Console(stderr=True).print(
            f"not alive and reporting within {once:g} s: {', '.join(unhealthy)}"
        )
        raise typer.Exit(1)
