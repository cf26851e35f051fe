"""Router restart in the middle of a move: every session reconnects by itself, the robot holds.

The router is killed (SIGKILL) and started again on the same port after ``DOWN_S``. While it is
down nothing reaches the bench either, so the robot's side is read from its own log: it must
report STALE_TARGET (its watchdog) and, when targets come back, be where it stopped. Every
service must declare its liveliness token again without being restarted; then the operator
re-engages and the next move must be tracked without an offset.
"""

from __future__ import annotations

import re
import time

import numpy as np

from schemas.messages import RobotStatus
from services.robot import RobotParams
from teleop.faults.checks import max_speed_m_s, offset_at_rest_m
from teleop.faults.harness import FaultHarness
from teleop.faults.impairment import MAX_OFFSET_M, SPEED_TOLERANCE
from teleop.faults.kill import MAX_HOLD_DRIFT_M
from teleop.faults.probe import RobotSamples
from teleop.up import PIPELINE

DOWN_S = 1.0
RECONNECT_TIMEOUT_S = 30.0
#: The robot node logs every status change with its TCP position (services/robot/node.py).
_STATUS_LINE = re.compile(
    r"status (\w+) \(engaged (True|False), tcp \[([-\d.e]+), ([-\d.e]+), ([-\d.e]+)\] m\)"
)


def robot_status_lines(text: str) -> list[tuple[str, np.ndarray]]:
    """(status, tcp position [m]) of each status change the robot logged, in order."""
    return [
        (m.group(1), np.array([float(m.group(i)) for i in (3, 4, 5)]))
        for m in _STATUS_LINE.finditer(text)
    ]


def run(h: FaultHarness) -> dict:
    path, clock, probe, stack = h.path, h.clock, h.probe, h.stack
    robot_log = h.log_dir / "robot.log"
    k = h.next_move()
    h.wait_path(path.move_start(k) + path.move_s / 2)
    log_offset = robot_log.stat().st_size
    restarts_before = dict(stack.restarts)
    last_before = probe.robot(since_ns=time.time_ns() - 1_000_000_000)
    kill_ns = time.time_ns()
    stack.restart_router(down_s=DOWN_S)
    up_mono, up_ns = time.monotonic_ns(), time.time_ns()
    services = [*PIPELINE, "ingest"]
    reconnect_s: dict[str, float | None] = {}
    for name in services:
        event = probe.wait_liveliness(
            name,
            alive=True,
            after_mono_ns=up_mono,
            timeout_s=max(0.0, RECONNECT_TIMEOUT_S - (time.monotonic_ns() - up_mono) / 1e9),
        )
        reconnect_s[name] = None if event is None else round((event.mono_ns - up_mono) / 1e9, 2)

    targets_back_s = _wait_targets_back(h, up_ns)
    h.sleep(0.1)  # the robot logs a status change right after publishing it
    changes = robot_status_lines(robot_log.read_bytes()[log_offset:].decode(errors="replace"))
    stale = [i for i, (status, _) in enumerate(changes) if status == "STALE_TARGET"]
    # Where the robot was when its watchdog fired, and at its next status change (targets back).
    stopped_at = changes[stale[0]][1] if stale else None
    resumed_at = changes[stale[0] + 1][1] if stale and stale[0] + 1 < len(changes) else None
    braking_m = _braking_distance_m(last_before)

    h.wait_settled()  # the robot catches up with the operator's motion during the outage first
    _, engaged_ns, j = h.reengage_in_hold()
    rest_ns = clock.epoch_ns(path.hold_end(j + 1) - 0.1)  # operator time
    h.wait_path(path.hold_end(j + 1))
    end_ns = h.wait_robot_source(rest_ns)

    truth_t, truth_p = probe.truth()
    robot = probe.robot()
    speed = max_speed_m_s(robot.between(kill_ns - 1_000_000_000, end_ns))
    offset = float(np.linalg.norm(offset_at_rest_m(truth_t, truth_p, robot, engaged_ns, rest_ns)))
    limit = RobotParams().ee_speed_limit_m_s
    held_mm = (
        None
        if stopped_at is None or resumed_at is None
        else 1e3 * float(np.linalg.norm(resumed_at - stopped_at))
    )
    no_restarts = stack.restarts == restarts_before
    out = {
        "down_s": DOWN_S,
        "reconnect_after_router_up_s": reconnect_s,
        "services_restarted": {
            n: stack.restarts.get(n, 0) - restarts_before.get(n, 0)
            for n in services
            if stack.restarts.get(n, 0) != restarts_before.get(n, 0)
        },
        "robot_fed_again_after_router_up_s": targets_back_s,
        "robot_watchdog_fired": bool(stale),
        "robot_moved_while_stale_mm": None if held_mm is None else round(held_mm, 3),
        "robot_braking_allowance_mm": round(1e3 * braking_m, 2),
        "max_tcp_speed_m_s": round(speed, 3),
        "speed_limit_m_s": limit,
        "offset_after_reengage_mm": round(1e3 * offset, 3),
    }
    ok = (
        all(v is not None for v in reconnect_s.values())
        and no_restarts
        and bool(stale)
        and held_mm is not None
        and held_mm <= 1e3 * (MAX_HOLD_DRIFT_M + braking_m)
        and speed <= SPEED_TOLERANCE * limit
        and offset <= MAX_OFFSET_M
    )
    return {"pass": bool(ok), **out}


def _wait_targets_back(h: FaultHarness, up_ns: int) -> float | None:
    """Seconds from the router's restart to the first robot state that is no longer stale."""
    deadline = time.monotonic() + RECONNECT_TIMEOUT_S
    while time.monotonic() < deadline:
        robot = h.probe.robot(since_ns=up_ns)
        fed = robot.status != RobotStatus.STALE_TARGET
        if fed.any():
            return round((int(robot.t_ns[int(fed.argmax())]) - up_ns) / 1e9, 2)
        h.sleep(0.05)
    return None


def _braking_distance_m(before: RobotSamples) -> float:
    """How far the robot may still go after its watchdog fires: v²/(2·stop_decel), v its
    speed over the last 50 ms before the router died."""
    recent = (
        before.between(int(before.t_ns[-1]) - 50_000_000, int(before.t_ns[-1]))
        if len(before)
        else before
    )
    speed = (
        max_speed_m_s(recent, window_s=0.02)
        if len(recent) > 2
        else RobotParams().ee_speed_limit_m_s
    )
    return speed**2 / (2 * RobotParams().stop_decel_m_s2)
