"""The tracking chain in virtual time, without processes or network
(``teleop bench tracking --offline``).

    virtual operator ──(Bluetooth model)──▶ kinematics pipeline ──▶ Synchroniser ──▶ robot core
       (ingest)                               (eq. 1-4)            (250/1000 Hz)     (MuJoCo, 1 kHz)

The services' own logic modules, stepped together at 1 kHz of simulated time: the operator's
samples arrive when its Bluetooth model delivers them, every hop over the bus costs a fixed
``hop_ms`` (zenoh on loopback: well under 1 ms), the sync checks its queue every 4th tick and
publishes a target every tick, the robot reports its state at 100 Hz. What the process run adds
(scheduling jitter of a loaded machine, lost messages) is absent, so the result is deterministic
given the seed and shows what the pipeline itself achieves. It scores the sync's target and the
robot's TCP separately against the operator's wrist (teleop.tracking, eq. 18-19), which tells
which part of the error the filter owes and which the robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.arm_model import ArmModel
from schemas.messages import Command, RobotStatus
from services.kinematics import KinematicsPipeline
from services.robot import RobotCore, RobotParams
from services.sync import Synchroniser, make_smoother
from sim.profile import SensorProfile
from sim.script import PATH_START_S
from sim.virtual import VirtualOperator, make_script
from teleop.bench.virtual_bus import STATE_EVERY_TICKS, VirtualBus
from teleop.tracking import TrackingResult, align
from teleop.up import shape_start_tcp, shoulder_rise_m_per_deg

TICK_NS = 1_000_000
SESSION = "offline"


@dataclass(frozen=True)
class OfflineOptions:
    shape: str = "square"
    path: Path | None = None  # wrist path CSV instead of the shape
    filter: str = "best"
    profile: str | SensorProfile = "paper"  # a built-in profile's name, or a profile
    scale: float = 1.0
    seed: int = 0
    duration_s: float = 24.0
    shoulder_rise_m_per_deg: float | None = (
        None  # the kinematics' shoulder model; None: the filter's own
    )
    hop_ms: float = 1.0  # bus delay of each hop (kinematics -> sync -> robot, robot -> sync)
    arm: str = "right"  # the arm the virtual operator wears the bands on


def run_offline(
    opts: OfflineOptions, robot_params: RobotParams | None = None
) -> dict[str, TrackingResult]:
    """Run the chain for ``opts.duration_s`` of simulated time; "target" and "tcp" results."""
    now = [1_700_000_000_000_000_000]
    arm = ArmModel()
    operator = VirtualOperator(
        make_script(arm, opts.shape, opts.path),
        opts.profile,
        opts.seed,
        clock=lambda: now[0],
        arm_side=opts.arm,
    )
    rise = (
        shoulder_rise_m_per_deg(opts.filter)
        if opts.shoulder_rise_m_per_deg is None
        else opts.shoulder_rise_m_per_deg
    )
    kinematics = KinematicsPipeline(arm, shoulder_rise_m_per_deg=rise)
    sync = Synchroniser(make_smoother(opts.filter, scale=opts.scale))
    if robot_params is None and opts.path is None:  # placed as `teleop up` places a shape's robot
        robot_params = RobotParams(start_tcp_position_m=shape_start_tcp(opts.shape))
    robot = RobotCore(robot_params)
    bus = VirtualBus(sync, robot, SESSION, opts.hop_ms)
    truth_t, truth_p, truth_q, target_log, tcp_log = [], [], [], [], []
    seq = 0
    operator.connect()
    for tick in range(int(opts.duration_s * 1e9 / TICK_NS)):
        now[0] += TICK_NS
        t = now[0]
        reading = operator.read()
        for sample in reading.imu:
            for inc in kinematics.add_sample(sample.band, sample.source_ts_ns, sample.quaternion):
                bus.send(t, "increment", inc.message(SESSION, seq))
                seq += 1
        for truth in reading.truth:
            truth_t.append(truth.source_ts_ns)
            truth_p.append(truth.wrist_position_m)
            truth_q.append(truth.forearm_quaternion)
        for command in reading.commands:
            msg = Command(
                session=SESSION, seq=0, source_ts_ns=t, kind=command.kind, issuer="virtual-operator"
            )
            sync.push_command(msg, t)
            robot.command(command.kind)
        target = bus.tick(tick, t)
        if target is not None:
            target_log.append(
                (t, target.position_m, target.quaternion, target.engaged, target.engaged, None)
            )
        robot.tick(t / 1e9)
        if tick % STATE_EVERY_TICKS == 0:
            engaged = bool(robot.last_output and robot.last_output.engaged)
            status = robot.snapshot().status
            tcp_log.append(
                (
                    t,
                    robot.sim.tcp_position.copy(),
                    robot.sim.tcp_quaternion.copy(),
                    engaged,
                    engaged and status is RobotStatus.OK,
                    status,
                )
            )
    truth_t, truth_p = np.array(truth_t, dtype=np.int64), np.array(truth_p)
    window = (
        operator.t0_ns + int(PATH_START_S * 1e9),
        operator.t0_ns + int(operator.script.path_end_s * 1e9),
    )
    return {
        name: align(
            truth_t,
            truth_p,
            np.array([r[0] for r in log], dtype=np.int64),
            np.array([r[1] for r in log]),
            np.array([r[3] for r in log]),
            scale=opts.scale,
            truth_q=np.array(truth_q),
            robot_q=np.array([r[2] for r in log]),
            following=np.array([r[4] for r in log]),
            window_ns=window,
            statuses=[r[5] for r in log] if name == "tcp" else None,
        )
        for name, log in (("target", target_log), ("tcp", tcp_log))
    }
