"""The verdict of ``make test-compose`` on a running container stack, taken from the host.

Asks ``teleop status --once --json --expect <every service>`` (the real command, over the zenoh
flags given after ``--``) until every service of the stack is alive and reporting, the robot is
engaged with status OK and no service counts a fault, and then for as long as the operator draws
its shape; exit code 1 with what was wrong at the first fault, or when the time is up.
``--refused``: the opposite, the router must not let this session in
(the secure stack without credentials).

    python -m teleop.compose_check [--timeout S] -- ZENOH_FLAGS
        (e.g. -c deploy/zenoh/open/client.json5 -e tcp/127.0.0.1:7447)
    # image names, free host ports, ... for the script:
    eval "$(python -m teleop.compose_check --env)"
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from common.net import free_tcp_port
from teleop.compose_gen import DEMO, IMAGE, REALTIME_BUDGET_US, ROUTER_IMAGE
from teleop.status import fault_counters, reporting

#: Each status query listens this long [s] (services publish their stats every second).
LISTEN_S = 3.0
#: How long the stack must stay healthy once it is [s]: the square is drawn in about 14 s.
HOLD_S = 20.0


def services() -> list[str]:
    return [spec.name for spec in DEMO.specs()]


def problems(report: dict, expected: list[str]) -> list[str]:
    """What keeps the stack from being healthy: services not reporting, the robot not engaged or
    not OK, faults counted (``report["problems"]``)."""
    found = [f"{name}: not alive and reporting" for name in expected if not reporting(report, name)]
    robot = report["robot"]
    if robot is None:
        found.append("robot: no state received")
    else:
        if not robot["engaged"]:
            found.append("robot: not engaged")
        if robot["status"] != "OK":
            found.append(f"robot: status {robot['status']}")
    return found + [p for p in report["problems"] if p not in found]


def status(
    zenoh_flags: list[str], expected: list[str], listen_s: float = LISTEN_S
) -> tuple[int, dict | None, str]:
    """One ``teleop status --once`` run: exit code, its JSON report (None if it printed none),
    stderr."""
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


def wait_healthy(zenoh_flags: list[str], timeout_s: float, hold_s: float) -> int:
    """Exit code 0 once the stack is healthy and stays so for ``hold_s`` (the operator's shape);
    1 at the first fault counted (counters only grow) or when ``timeout_s`` is up."""
    expected = services()
    start = time.monotonic()
    healthy_since = None
    while True:
        code, report, err = status(zenoh_flags, expected)
        found = (
            problems(report, expected)
            if report is not None
            else [err.splitlines()[-1] if err else f"exit {code}"]
        )
        elapsed = time.monotonic() - start
        if not found and code == 0:
            healthy_since = elapsed if healthy_since is None else healthy_since
            if elapsed - healthy_since >= hold_s:
                robot = report["robot"]
                print(
                    f"healthy from {healthy_since:.0f} s to {elapsed:.0f} s: {', '.join(expected)} "
                    f"alive and reporting; robot {robot['status']}, engaged; no faults counted"
                )
                return 0
        elif report is not None and (healthy_since is not None or fault_counters(report)):
            return _fail(
                f"unhealthy at {elapsed:.0f} s"
                + (f" (healthy from {healthy_since:.0f} s)" if healthy_since else ""),
                found,
                report,
            )
        elif elapsed > timeout_s:
            return _fail(f"not healthy after {elapsed:.0f} s", found, report)
        print(
            f"  {elapsed:4.0f} s: "
            + ("; ".join(found[:4]) + (" ..." if len(found) > 4 else "") or "healthy")
        )
        time.sleep(1.0)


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
    parser.add_argument("--timeout", type=float, default=240.0, help="Give up after this long [s].")
    parser.add_argument(
        "--hold", type=float, default=HOLD_S, help="Healthy for this long [s] to pass."
    )
    parser.add_argument(
        "--refused", action="store_true", help="Pass only if the session is refused."
    )
    parser.add_argument(
        "--env",
        action="store_true",
        help="Print what deploy/test_compose.sh needs as "
        "shell assignments (free host ports too) and exit.",
    )
    parser.add_argument("zenoh", nargs="*", help="teleop status's zenoh flags (after --).")
    args = parser.parse_args(argv)
    if args.env:  # one Python start for the script (imports take tens of seconds on a busy host)
        ports = ["TELEOP_ROUTER_PORT"] + [
            f"TELEOP_HOST_PORT_{p}" for s in DEMO.specs() for p in s.ports
        ]
        print(
            f"image={IMAGE} router_image={ROUTER_IMAGE} "
            f"realtime_us={sum(REALTIME_BUDGET_US.values())} containers={len(DEMO.specs()) + 1}"
        )
        print("export " + " ".join(f"{name}={free_tcp_port()}" for name in ports))
        return 0
    return (
        refused(args.zenoh) if args.refused else wait_healthy(args.zenoh, args.timeout, args.hold)
    )


if __name__ == "__main__":
    sys.exit(main())
