"""The verdict of ``make test-compose`` on a running container stack, taken from the host.

Watches the session (the board ``teleop status`` shows, one zenoh session over the flags given
after ``--``) in two phases, and confirms the verdict with the real ``teleop status --once --json
--expect <every service>`` at the end:

1. *settling*: until every service is alive and reporting, the robot engaged (the virtual
   operator's ENGAGE comes about 7 s after its stream starts, and the stream waits for every
   service), and no service or the robot in a fault status. Fault counters are not judged here:
   a stack that is still connecting counts start-up transients that say nothing about it (sync's
   1 kHz targets held up while the other containers import their libraries are dropped as stale
   by the robot; the first forearm samples can come before any upper-arm sample to pair them
   with). ``--timeout`` bounds this phase.
2. *steady*: for ``--hold`` seconds from the first stats every service published after it
   settled (the baseline), the operator draws its shape: a service not alive, the robot
   disengaged or not moving as told (a status other than OK or SPEED_LIMITED), a fault status,
   or any fault counter *rising* over the baseline fails at once.

Exit code 0 only after both phases. ``--refused``: the opposite, the router must not let this
session in (the secure stack without credentials).

    python -m teleop.compose_check [--timeout S] [--hold S] -- \
        -c deploy/zenoh/open/client.json5 -e tcp/127.0.0.1:7447
    eval "$(python -m teleop.compose_check --env)"   # image names, free ports, ... for the script
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import typer
import zenoh

from common.cli import single_command_app
from common.net import free_tcp_port
from common.zenoh_args import zenoh_command
from teleop.compose_gen import DEMO, IMAGE, ROUTER_IMAGE, parent_rt_runtime_us
from teleop.status import fault_counters, reporting, watch_session

#: The final ``teleop status --once`` listens this long [s] (services publish stats every second).
LISTEN_S = 3.0
#: How long the settled stack is watched [s]: the square is drawn in about 14 s from the engage.
HOLD_S = 20.0
#: How often the board is judged [s].
SAMPLE_S = 1.0
#: Robot statuses of an engaged arm doing what it is told: following, or lagging a fast target
#: within the governor's speed limit (a square's corners). Limits, slow-downs, halts and faults
#: are not a healthy demo.
FOLLOWING = ("OK", "SPEED_LIMITED")


def services() -> list[str]:
    return [spec.name for spec in DEMO.specs()]


def problems(report: dict, expected: list[str]) -> list[str]:
    """What keeps the stack from being settled, counters aside: services not alive and reporting,
    the robot not engaged or not following, services in a fault status."""
    found = [f"{name}: not alive and reporting" for name in expected if not reporting(report, name)]
    robot = report["robot"]
    if robot is None:
        found.append("robot: no state received")
    else:
        if not robot["engaged"]:
            found.append("robot: not engaged")
        if robot["status"] not in FOLLOWING:
            found.append(f"robot: status {robot['status']}")
    found += [
        f"{name}: status {s['status']}"
        for name, s in report["services"].items()
        if s["status_fault"] and name != "robot"  # the robot's: from its RobotState, above
    ]
    return found


def rising(report: dict, baseline: dict[str, int]) -> list[str]:
    """The fault counters that grew over ``baseline`` (``teleop.status.fault_counters``)."""
    return [
        f"{name} rose from {baseline.get(name, 0)} to {count}"
        for name, count in fault_counters(report).items()
        if count > baseline.get(name, 0)
    ]


@dataclass
class Judge:
    """The two-phase verdict over a series of reports (pure: reports and times in, a verdict out).

    :meth:`step` returns None while undecided, else ``(passed, what, found)``. Times [s] from the
    start of the check.
    """

    expected: list[str]
    timeout_s: float
    hold_s: float
    settled_s: float | None = None
    baseline: dict[str, int] | None = None
    baseline_s: float | None = None
    found: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.expected:  # a verdict over no service would pass anything
            raise ValueError("no service to expect")

    def step(self, report: dict | None, t_s: float) -> tuple[bool, str, list[str]] | None:
        self.found = problems(report, self.expected) if report is not None else ["no report"]
        if self.settled_s is None:
            if not self.found:
                self.settled_s = t_s
            elif t_s > self.timeout_s:
                return False, f"not settled after {t_s:.0f} s", self.found
            return None
        if self.found:
            return (
                False,
                f"unhealthy at {t_s:.0f} s (settled at {self.settled_s:.0f} s)",
                self.found,
            )
        if self.baseline is None:
            # Counts made before it settled may still arrive in stats published before then.
            if all(
                report["services"][name]["stats_age_s"] < t_s - self.settled_s
                for name in self.expected
            ):
                self.baseline, self.baseline_s = fault_counters(report), t_s
            return None
        self.found = rising(report, self.baseline)
        if self.found:
            return False, f"faults counted in steady state at {t_s:.0f} s", self.found
        if t_s - self.baseline_s >= self.hold_s:
            return True, self.summary(report, t_s), []
        return None

    def final(self, code: int, report: dict | None) -> tuple[bool, str, list[str]]:
        """Judge the real ``teleop status --once --expect`` run after the steady phase."""
        found = [] if code == 0 else [f"teleop status exited with {code}"]
        if report is None:
            return False, "teleop status printed no report", found
        found += problems(report, self.expected) + rising(report, self.baseline or {})
        return not found, "teleop status --expect", found

    def summary(self, report: dict, t_s: float) -> str:
        robot = report["robot"]
        counted = fault_counters(report)
        transients = (
            ", ".join(f"{k} = {v}" for k, v in self.baseline.items()) if self.baseline else "none"
        )
        return (
            f"settled at {self.settled_s:.0f} s, steady from {self.baseline_s:.0f} to {t_s:.0f} s: "
            f"{', '.join(self.expected)} alive and reporting; robot engaged, {robot['status']}; "
            f"no fault status, no fault counter rising (start-up counts: {transients}; "
            f"now {len(counted)} nonzero)"
        )


def zenoh_config(flags: list[str]) -> zenoh.Config:
    """The zenoh flags parsed as every teleop command parses them (common/zenoh_args.py)."""

    def config(zconf: zenoh.Config) -> zenoh.Config:
        return zconf

    command = typer.main.get_command(single_command_app(zenoh_command(config)))
    return command.main(list(flags), standalone_mode=False)


def status(
    zenoh_flags: list[str], expected: list[str], listen_s: float = LISTEN_S
) -> tuple[int, dict | None, str]:
    """One ``teleop status --once`` run: exit code, JSON report (None: none printed), stderr."""
    teleop = Path(sys.executable).with_name("teleop")
    argv = [
        str(teleop),
        "status",
        "--once",
        f"{listen_s:g}",
        "--json",
        "--session",
        DEMO.session,
        *[f"--expect={name}" for name in expected],
        *zenoh_flags,
    ]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=listen_s + 60)
    try:
        report = json.loads(proc.stdout)
    except json.JSONDecodeError:
        report = None
    return proc.returncode, report, proc.stderr.strip()


def check(zenoh_flags: list[str], timeout_s: float, hold_s: float) -> int:
    """Exit code 0 once the stack settled and stayed healthy for ``hold_s`` (see the module)."""
    judge = Judge(services(), timeout_s, hold_s)
    start = time.monotonic()
    with watch_session(zenoh_config(zenoh_flags), DEMO.session) as board:
        verdict, shown = None, None
        while verdict is None:
            time.sleep(SAMPLE_S)
            report = board.report(time.time_ns())
            elapsed = time.monotonic() - start
            verdict = judge.step(report, elapsed)
            line = "; ".join(judge.found[:4]) + (" ..." if len(judge.found) > 4 else "")
            phase = "settling" if judge.settled_s is None else "steady"
            if verdict is None and (line, phase) != shown:  # what changed, not every second
                print(f"  {elapsed:4.0f} s: {phase}: {line or 'healthy'}", flush=True)
                shown = (line, phase)
    passed, what, found = verdict
    if not passed:
        return _fail(what, found, report)
    print(what)
    code, report, err = status(zenoh_flags, judge.expected)
    passed, what, found = judge.final(code, report)
    if not passed:
        return _fail(what, found + ([err] if err else []), report)
    print(f"{what}: every service alive and reporting, robot {report['robot']['status']}, engaged")
    return 0


def _fail(what: str, found: list[str], report: dict | None) -> int:
    print(f"{what}: " + "; ".join(found), file=sys.stderr)
    if report is not None:
        print(json.dumps(report, indent=1), file=sys.stderr)
    return 1


def refused(zenoh_flags: list[str]) -> int:
    code, report, _ = status(zenoh_flags, [], listen_s=2.0)
    if code != 0 and not (report and report["services"]):
        print("refused, as it must be: no session without credentials")
        return 0
    print("the router let a client without credentials see the session", file=sys.stderr)
    return 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--timeout", type=float, default=240.0, help="Give up settling after this long [s]."
    )
    parser.add_argument(
        "--hold", type=float, default=HOLD_S, help="Steady for this long [s] to pass."
    )
    parser.add_argument(
        "--refused", action="store_true", help="Pass only if the session is refused."
    )
    parser.add_argument(
        "--env",
        action="store_true",
        help="Print what deploy/test_compose.sh needs as shell assignments (free host ports too).",
    )
    parser.add_argument("zenoh", nargs="*", help="teleop status's zenoh flags (after --).")
    args = parser.parse_args(argv)
    if args.env:  # one Python start for the script (imports take tens of seconds on a busy host)
        ports = ["TELEOP_ROUTER_PORT"] + [
            f"TELEOP_HOST_PORT_{p}" for s in DEMO.specs() for p in s.ports
        ]
        realtime_us = parent_rt_runtime_us()
        print(
            f"image={IMAGE} router_image={ROUTER_IMAGE} realtime_us={realtime_us} "
            f"containers={len(DEMO.specs()) + 1}"
        )
        print("export " + " ".join(f"{name}={free_tcp_port()}" for name in ports))
        return 0
    return refused(args.zenoh) if args.refused else check(args.zenoh, args.timeout, args.hold)


if __name__ == "__main__":
    sys.exit(main())
