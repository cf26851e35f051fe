"""kill -9 of a service in the middle of a move, restart, re-engage, track again.

Per service: the bench's own zenoh session sees the service's liveliness token vanish (DELETE)
and times it from the kill; the stack restarts the process (``Stack.watch_once``, as ``teleop
up`` does); the robot must hold while the pipeline is broken and never move faster than its
speed limit; once the service is back, the operator opens and closes the clutch during the next
hold, and the move after that must be tracked without an offset (measured at rest at the end of
the following hold, T_R and T_H both from the re-engage).

What "hold" means depends on who died: without sync the robot's watchdog stops it (STALE_TARGET)
until the operator re-engages; without kinematics or ingest the increments stop and sync holds
the target (until kinematics is back and starts a new increment chain); without emg the arm
keeps following (only the gripper depends on it); a killed robot takes its simulation with it,
and the restarted one starts at its home pose.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from services.robot import RobotParams
from teleop.faults.checks import (
    drift_m,
    max_speed_m_s,
    offset_at_rest_m,
    split_by_process,
    statuses,
    tracking_rmse_m,
)
from teleop.faults.harness import FaultHarness
from teleop.faults.impairment import MAX_OFFSET_M, SPEED_TOLERANCE

#: Services killed by default, in this order (ingest is the operator: see kill_operator). The
#: robot last: its restart brings the arm back to its home pose.
SERVICES = ("sync", "kinematics", "emg", "robot")
#: Liveliness must report a dead service within this [s] (issue 7).
MAX_DETECTION_S = 0.2
#: The robot "holds" if its TCP stays within this of where it stopped [m].
MAX_HOLD_DRIFT_M = 0.001
#: The hold is judged from this long after the kill (watchdog 0.1 s + braking) [s].
SETTLE_S = 0.4
#: How long a service may take to come back (imports on a busy machine) [s].
RESTART_TIMEOUT_S = 120.0


def kill(h: FaultHarness, service: str) -> dict:
    """One kill -9 of ``service`` mid-move; figures and pass/fail."""
    path, clock, probe = h.path, h.clock, h.probe
    k = h.next_move()
    h.wait_path(path.move_start(k) + path.move_s / 2)
    restarts_before = h.stack.restarts.get(service, 0)
    kill_mono, kill_ns = time.monotonic_ns(), time.time_ns()
    os.kill(h.stack.procs[service].pid, signal.SIGKILL)
    gone = probe.wait_liveliness(service, alive=False, after_mono_ns=kill_mono, timeout_s=5.0)
    back = h.wait_token(service, alive=True, after_mono_ns=kill_mono, timeout_s=RESTART_TIMEOUT_S)
    if back is None:
        raise TimeoutError(f"{service} did not come back within {RESTART_TIMEOUT_S:.0f} s")
    back_ns = back.epoch_ns

    h.wait_settled()
    reengage_cmd_ns, engaged_ns, j = h.reengage_in_hold()
    rest_ns = clock.epoch_ns(path.hold_end(j + 1) - 0.1)  # operator time
    h.wait_path(path.hold_end(j + 1))
    end_ns = h.wait_robot_source(
        rest_ns
    )  # epoch time: the robot has had the operator's data up to rest_ns

    truth_t, truth_p = probe.truth()
    robot = probe.robot()
    out: dict = {
        "detected_ms": None if gone is None else round((gone.mono_ns - kill_mono) / 1e6, 1),
        "detection_limit_ms": 1e3 * MAX_DETECTION_S,
        "restarted": h.stack.restarts.get(service, 0) > restarts_before,
        "back_after_s": round((back_ns - kill_ns) / 1e9, 2),
    }
    # Until when the robot must hold: sync dead = until the re-engage; kinematics dead = until it is
    # back (sync then starts from the new increment chain); a restarted robot = until the re-engage.
    hold_end_ns = {"sync": reengage_cmd_ns, "kinematics": back_ns, "robot": reengage_cmd_ns}.get(
        service
    )
    held = True
    if hold_end_ns is not None:
        runs = split_by_process(robot.between(kill_ns + int(SETTLE_S * 1e9), hold_end_ns))
        window = (
            runs[-1] if runs else robot.between(0, -1)
        )  # the restarted robot's, if it was the one
        out["hold_drift_mm"] = round(1e3 * drift_m(window), 3)
        out["statuses_while_broken"] = statuses(robot.between(kill_ns, hold_end_ns))
        held = len(window) > 0 and drift_m(window) <= MAX_HOLD_DRIFT_M
    grip_ok = True
    if service == "emg":
        # The restarted emg must decide with the run's model, not retrain on whatever comes.
        grips = probe.grips_between(back_ns, end_ns)
        relaxed = not probe.grip_intent_between(back_ns - 1_000_000_000, rest_ns)
        out["grip_decisions_after_restart"] = len(grips)
        out["grip_closed_while_relaxed"] = sum(grips) if relaxed else None
        grip_ok = len(grips) > 0 and (not relaxed or sum(grips) == 0)
    speed = max_speed_m_s(robot.between(kill_ns - 1_000_000_000, end_ns))
    offset = float(np.linalg.norm(offset_at_rest_m(truth_t, truth_p, robot, engaged_ns, rest_ns)))
    limit = RobotParams().ee_speed_limit_m_s
    out.update(
        {
            "max_tcp_speed_m_s": round(speed, 3),
            "speed_limit_m_s": limit,
            "offset_after_reengage_mm": round(1e3 * offset, 3),
            "tracking_rmse_after_reengage_mm": round(
                1e3 * tracking_rmse_m(truth_t, truth_p, robot, engaged_ns, rest_ns), 2
            ),
        }
    )
    out["pass"] = bool(
        gone is not None
        and (gone.mono_ns - kill_mono) / 1e9 <= MAX_DETECTION_S
        and out["restarted"]
        and held
        and grip_ok
        and speed <= SPEED_TOLERANCE * limit
        and offset <= MAX_OFFSET_M
    )
    return {"pass": out.pop("pass"), **out}


def run(h: FaultHarness, services: tuple[str, ...] = SERVICES) -> dict[str, dict]:
    """Each service in turn; one that cannot be measured is a failure, the others still run."""
    out: dict[str, dict] = {}
    for service in services:
        try:
            out[service] = kill(h, service)
        except (TimeoutError, ValueError) as exc:
            out[service] = {"pass": False, "error": f"{type(exc).__name__}: {exc}"}
    return out


def kill_operator(h: FaultHarness) -> dict:
    """kill -9 of ingest (the operator's bands) mid-move: detected, and the robot holds.

    Not restarted: ``teleop up`` runs the operator's script once (``restart=False``), and a new
    script would start from its calibration pose.
    """
    path, probe = h.path, h.probe
    k = h.next_move()
    h.wait_path(path.move_start(k) + path.move_s / 2)
    kill_mono, kill_ns = time.monotonic_ns(), time.time_ns()
    os.kill(h.stack.procs["ingest"].pid, signal.SIGKILL)
    gone = probe.wait_liveliness("ingest", alive=False, after_mono_ns=kill_mono, timeout_s=5.0)
    h.sleep(2.0)
    robot = probe.robot()
    window = robot.between(kill_ns + int(SETTLE_S * 1e9), time.time_ns())
    speed = max_speed_m_s(robot.between(kill_ns - 1_000_000_000, time.time_ns()))
    limit = RobotParams().ee_speed_limit_m_s
    detected = None if gone is None else (gone.mono_ns - kill_mono) / 1e9
    ok = (
        detected is not None
        and detected <= MAX_DETECTION_S
        and len(window) > 0
        and drift_m(window) <= MAX_HOLD_DRIFT_M
        and speed <= SPEED_TOLERANCE * limit
    )
    return {
        "pass": bool(ok),
        "detected_ms": None if detected is None else round(1e3 * detected, 1),
        "detection_limit_ms": 1e3 * MAX_DETECTION_S,
        "restarted": False,
        "hold_drift_mm": round(1e3 * drift_m(window), 3),
        "statuses_while_broken": statuses(robot.between(kill_ns, time.time_ns())),
        "max_tcp_speed_m_s": round(speed, 3),
        "speed_limit_m_s": limit,
    }
