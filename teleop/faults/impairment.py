"""Network impairment of the sensor and increment paths during motion, then recovery.

For each impairment, the running processes are told (``control=1``, common/impair.py) to impair
their IMU, EMG and increment puts from just before a move until the end of the next move; the
operator then holds still, and at the end of that hold we measure the robot's offset from the
wrist path (T_R − T_H since the engage) and the fastest TCP motion meanwhile. The same increments,
as the bench received them, also go through the paper's filter offline: pure increments turn
every lost one into a permanent offset, which is what the absolute pose in each increment
prevents.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from schemas.messages import CommandKind
from services.robot import RobotParams
from teleop.faults.checks import (
    max_speed_m_s,
    measured_at_source_ns,
    offset_at_rest_m,
    paper_filter_offsets_m,
)
from teleop.faults.harness import FaultHarness

#: name -> the impairment (common/impair.py syntax) during two moves and the hold between.
IMPAIRMENTS: dict[str, str] = {
    "none": "",
    "loss_20pct": "loss=0.2",
    # for BURST_S in each move, the sensor path then the increment path: _steps
    "burst_300ms": "loss=1",
    "delay_50ms_jitter_50ms": "delay=50,jitter=50",
    "duplication_20pct": "dup=0.2",
    "reordering_20pct": "reorder=0.2",
}
#: Length of each burst of total loss [s], centred on the peak speed of each of the two moves.
BURST_S = 0.3
#: The burst hits the sensor path (bands -> kinematics) in the first move, the increment path
#: (kinematics -> sync) in the second: only the second loses increments.
BURST_KEYS = ("teleop/*/imu/**|teleop/*/emg/raw", "teleop/*/arm/increment")
#: The robot's accumulated offset at rest must stay below this [m] (issue 7).
MAX_OFFSET_M = 0.001
#: Measured TCP speed may exceed the governor's limit by this factor (PD tracking, sampling).
SPEED_TOLERANCE = 1.10
#: Counters of the impaired link (common/impair.py) summed over the keys of a service.
_LINK_COUNTERS = ("impair_lost", "impair_duplicated", "impair_reordered")
#: Counters of the sync's increment stream bookkeeping (services/sync/stream.py).
_STREAM_COUNTERS = (
    "increments_lost",
    "increments_duplicate",
    "increments_out_of_order",
    "increments_late",
)


@dataclass
class _Phase:
    name: str
    spec: str
    on_ns: int  # epoch
    off_ns: int  # epoch
    rest_ns: int  # operator time: end of the rest window that measures the offset


def run(h: FaultHarness, names: list[str] | None = None) -> dict[str, dict]:
    """Every impairment in turn on the running stack; per impairment, figures and pass/fail."""
    path, clock = h.path, h.clock
    phases: list[_Phase] = []
    for name in names or list(IMPAIRMENTS):
        k = h.next_move()
        on = 0
        for t_s, spec in _steps(h, name, k):
            h.wait_path(t_s)
            on = on or time.time_ns()
            h.probe.impair(spec)
        h.wait_path(path.move_end(k + 1))
        h.probe.impair("")
        off = time.time_ns()
        phases.append(
            _Phase(name, IMPAIRMENTS[name], on, off, clock.epoch_ns(path.hold_end(k + 1) - 0.1))
        )
    h.wait_path(path.hold_end(k + 1) + 1.2)  # the stats period after the last phase
    h.wait_robot_source(phases[-1].rest_ns)
    return report(h, phases)


def _steps(h: FaultHarness, name: str, k: int) -> list[tuple[float, str]]:
    """(path time [s], spec) of the impairment changes of one phase starting with move k."""
    path, spec = h.path, IMPAIRMENTS[name]
    if name != "burst_300ms":
        return [(path.move_start(k) - 0.05, spec)]
    steps = []
    for move, keys in zip((k, k + 1), BURST_KEYS):
        middle = path.move_start(move) + path.move_s / 2
        steps += [(middle - BURST_S / 2, f"{spec},keys={keys}"), (middle + BURST_S / 2, "")]
    return steps


def report(h: FaultHarness, phases: list[_Phase]) -> dict[str, dict]:
    probe = h.probe
    truth_t, truth_p = probe.truth()
    robot = probe.robot()
    engage_cmd = next(recv for recv, c in probe.commands if c.kind is CommandKind.ENGAGE)
    paper = paper_filter_offsets_m(
        list(probe.increments), engage_cmd, truth_t, truth_p, [p.rest_ns for p in phases]
    )
    limit = RobotParams().ee_speed_limit_m_s
    out: dict[str, dict] = {}
    paper_before = np.zeros(3)
    for phase, paper_now in zip(phases, paper):
        offset = offset_at_rest_m(truth_t, truth_p, robot, h.engage_ns, phase.rest_ns)
        at_rest_ns = measured_at_source_ns(robot, phase.rest_ns) or int(robot.t_ns[-1])
        speed = max_speed_m_s(robot.between(phase.on_ns - 500_000_000, at_rest_ns))
        link = {
            c: sum(_counter_delta(h, s, c, phase) for s in ("ingest", "kinematics"))
            for c in _LINK_COUNTERS
        }
        stream = {c: _counter_delta(h, "sync", c, phase) for c in _STREAM_COUNTERS}
        offset_m = float(np.linalg.norm(offset))
        out[phase.name] = {
            "pass": bool(offset_m <= MAX_OFFSET_M and speed <= SPEED_TOLERANCE * limit),
            "spec": (
                f"{phase.spec} for {BURST_S:g} s: sensor path "
                "in one move, increment path in the next"
                if phase.name == "burst_300ms"
                else phase.spec or "none"
            ),
            "offset_at_rest_mm": round(1e3 * offset_m, 3),
            "offset_limit_mm": 1e3 * MAX_OFFSET_M,
            "paper_filter_offset_mm": round(1e3 * float(np.linalg.norm(paper_now)), 3),
            "paper_filter_offset_added_mm": round(
                1e3 * float(np.linalg.norm(paper_now - paper_before)), 3
            ),
            "max_tcp_speed_m_s": round(speed, 3),
            "speed_limit_m_s": limit,
            "link": link,
            "sync_stream": stream,
        }
        paper_before = paper_now
    return out


def _counter_delta(h: FaultHarness, service: str, prefix: str, phase: _Phase) -> int:
    """Change of a counter (summed over its keys) between the last stats before the phase began
    and the first stats at least 0.3 s after it ended."""
    history = h.probe.stats.get(service, [])

    def total(stats) -> int:
        return sum(
            v for k, v in stats.counters.items() if k == prefix or k.startswith(prefix + ":")
        )

    before = [s for recv, s in history if recv < phase.on_ns]
    after = [s for recv, s in history if recv > phase.off_ns + 300_000_000]
    if not after:
        return -1  # no stats came: reported, not guessed
    return total(after[0]) - (total(before[-1]) if before else 0)
