"""``teleop bench faults``: network impairment, kill -9, router
restart and bad input on the real processes.

One stack (router + every service as a process) runs a virtual operator whose wrist moves along
the sides of a small square with holds in between (teleop/faults/operator.py); the scenarios run
one after the other on it, each acting in the middle of a move and measuring at rest:

- ``impairment``: loss 20 %, 300 ms bursts, 50 ms delay + 50 ms jitter, duplication, reordering
  on the sensor and increment paths, then recovery: offset at rest <= 1 mm, TCP speed within the
  limit; the paper's pure-increment filter on the same increments, for comparison;
- ``bad_input``: invalid and stale payloads on every key, in a hold once the robot has settled:
  each counted and dropped, the robot moves less than 0.2 mm, nobody dies;
- ``kill``: kill -9 of sync, kinematics, robot and emg in turn: liveliness sees it within 200 ms,
  the robot holds, the stack restarts the service, tracking resumes after a re-engage;
- ``router``: the router killed and restarted: everyone reconnects, the robot holds meanwhile;
- ``operator``: kill -9 of ingest (last: the operator is gone afterwards): detected, robot holds.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from teleop.faults import bad_input, impairment, kill, router
from teleop.faults.harness import FaultHarness

SCENARIOS = ("impairment", "bad_input", "kill", "router", "operator")

log = logging.getLogger("faults")
#: Operator samples arriving later than this mean an overloaded machine (normally about 1 ms).
MAX_OPERATOR_LAG_MS = 100.0


def run_scenarios(
    log_dir: Path,
    scenarios: tuple[str, ...] = SCENARIOS,
    filter_name: str = "best",
    console: Console | None = None,
) -> dict:
    """Run the scenarios in order on one stack; the report (what ``--json`` prints)."""
    console = console or Console(stderr=True)
    unknown = set(scenarios) - set(SCENARIOS)
    if unknown:
        raise ValueError(f"unknown scenarios {sorted(unknown)}; choose from {', '.join(SCENARIOS)}")
    start = time.monotonic()
    results: dict[str, dict] = {}
    lags: dict[str, float] = {}
    with (
        console.status("starting the stack") as status,
        FaultHarness(log_dir, filter_name=filter_name) as h,
    ):
        runners = {
            "impairment": lambda: impairment.run(h),
            "bad_input": lambda: bad_input.run(h),
            "kill": lambda: kill.run(h),
            "router": lambda: router.run(h),
            "operator": lambda: kill.kill_operator(h),
        }
        for name in (s for s in SCENARIOS if s in scenarios):  # the operator's loss must come last
            status.update(f"scenario {name}")
            h.probe.take_lag_ms()
            try:
                results[name] = runners[name]()
            except (
                Exception
            ) as exc:  # one broken scenario is a failure to report, not the end of the bench
                log.exception("scenario %s failed", name)
                results[name] = {"pass": False, "error": f"{type(exc).__name__}: {exc}"}
            lags[name] = round(h.probe.take_lag_ms(), 1)
        lag_ms = h.probe.max_truth_lag_ns / 1e6
    report = {
        "pass": _all_passed(results),
        "duration_s": round(time.monotonic() - start, 1),
        "filter": filter_name,
        "operator_max_lag_ms": round(lag_ms, 1),
        "operator_max_lag_ms_per_scenario": lags,
        "scenarios": results,
    }
    if lag_ms > MAX_OPERATOR_LAG_MS:
        report["warning"] = (
            f"the operator's samples arrived up to {lag_ms:.0f} ms late: this machine could not "
            "run the stack in real time, so timing figures are not representative"
        )
    return report


def _all_passed(verdicts: dict[str, dict]) -> bool:
    """True if there is at least one verdict and every one passed: no cases is no pass."""
    return bool(verdicts) and all(_passed(v) for v in verdicts.values())


def _passed(result: dict) -> bool:
    """A scenario's verdict: its own 'pass', or all of its cases' (impairment, kill);
    no case fails."""
    if "pass" in result:
        return bool(result["pass"])
    return _all_passed(result)


def faults(
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
    only: Annotated[
        str | None, typer.Option(help=f"Comma-separated subset of: {', '.join(SCENARIOS)}.")
    ] = None,
    filter: Annotated[
        str, typer.Option("--filter", help="Sync filter of the live stack: paper or best.")
    ] = "best",
    log_dir: Annotated[Path, typer.Option(help="Per-process logs.")] = Path("out/bench-faults"),
) -> None:
    """Fault injection on the real processes: per scenario pass/fail with figures
    (a few minutes)."""
    scenarios = tuple(s.strip() for s in only.split(",")) if only else SCENARIOS
    unknown = sorted(set(scenarios) - set(SCENARIOS))
    if unknown:
        raise typer.BadParameter(
            f"unknown scenarios {unknown}; choose from {', '.join(SCENARIOS)}", param_hint="--only"
        )
    report = run_scenarios(log_dir, scenarios, filter)
    if json_out:
        print(json.dumps(report, indent=2))
    else:
        _print_tables(report)
    raise typer.Exit(0 if report["pass"] else 1)


def _print_tables(report: dict) -> None:
    console = Console()
    table = Table(
        title=f"teleop bench faults ({report['filter']} filter, {report['duration_s']:.0f} s)"
    )
    table.add_column("scenario")
    table.add_column("case")
    table.add_column("result")
    table.add_column("figures")
    for name, result in report["scenarios"].items():
        cases = {"": result} if "pass" in result else result
        for case, figures in cases.items():
            shown = ", ".join(
                f"{k}={v}"
                for k, v in figures.items()
                if k != "pass" and not isinstance(v, (dict, list))
            )
            table.add_row(name, case, "pass" if figures["pass"] else "FAIL", shown)
    console.print(table)
    if "warning" in report:
        console.print(f"warning: {report['warning']}")
    console.print("all scenarios passed" if report["pass"] else "some scenarios FAILED")
