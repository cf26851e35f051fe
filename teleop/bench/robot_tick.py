"""Cost of one 1 kHz control tick (governor + IK + PD + mj_step), without the bus.

``python -m teleop.bench.robot_tick [--seconds 3]`` prints p50 / p99 [µs] of the whole tick and of
its parts while the TCP follows a 0.3 m/s circle, with a new target every tick, and the mean
CPU time of one conversion + tick (the parts' timers included), which other
processes on a busy machine inflate less than wall time. "tick" is the
whole tick (accepting the target, governor, IK, controller, physics); "ik" is the IK step with the
kinematics of the command it returns (the node's "ik" timing); "convert target" is the
validation the node does on the zenoh thread, outside the tick; the parts include the timer's own
overhead of about 0.3 µs each.

``--paced`` runs the ticks at 1 kHz as the node does (a real-time RateLoop sleeping between them)
instead of back to back: on a virtual machine the same tick then costs several times as much, the
cost of giving the CPU up between ticks that the in-stack timings of ``teleop bench latency`` carry
too. ``--warm-twin`` runs an identical second core's tick just before each measured one (untimed),
so the measured tick finds its code warm in the CPU's caches: what it saves is what the code going
cold between ticks costs. The runs that made the IK and the governor compiled calls:
docs/realtime.md.
"""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np
import typer

from common.rate import RateLoop
from schemas.messages import RobotTarget
from services.robot import CONTROL_PERIOD_S, RobotCore, RobotParams, goal_from_target


def measure(
    seconds: float = 3.0, paced: bool = False, warm_twin: bool = False, ik: str = "qp"
) -> tuple[dict[str, np.ndarray], float]:
    """Per-tick durations [µs] of the tick and its parts, following a circle for ``seconds``, and
    the mean CPU time of one conversion + tick [µs]; ``paced``: one tick per 1 kHz period;
    ``warm_twin``: a second core ticks on the same target just before each measured tick (its time
    not counted); ``ik``: RobotParams.ik_solver."""
    params = RobotParams(ik_solver=ik)
    core = RobotCore(params)
    twin = RobotCore(params) if warm_twin else None
    start = core.sim.tcp_position
    quaternion = tuple(core.sim.tcp_quaternion)
    parts = {
        name: [] for name in ("convert target", "tick", "governor", "ik", "controller", "mj_step")
    }
    clock = time.perf_counter_ns

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            t0 = clock()
            out = fn(*args, **kwargs)
            parts[name].append(clock() - t0)
            return out

        return wrapper

    core.governor.update = timed("governor", core.governor.update)
    core.ik.step = timed("ik", core.ik.step)
    core.controller.torque = timed("controller", core.controller.torque)
    core.sim.step = timed("mj_step", core.sim.step)
    ticks = int(seconds / CONTROL_PERIOD_S)
    loop = RateLoop(1.0 / CONTROL_PERIOD_S, realtime=True) if paced else None
    cpu_time = 0
    for k in range(ticks):
        now = k * CONTROL_PERIOD_S
        p = start + 0.08 * np.array([np.cos(3.75 * now) - 1.0, np.sin(3.75 * now), 0.0])
        msg = RobotTarget(
            session="bench",
            seq=k,
            source_ts_ns=k,
            position_m=tuple(p),
            quaternion=quaternion,
            gripper_closed=False,
            engaged=True,
        )
        if twin is not None:
            twin.accept(goal_from_target(msg, now, twin.params.max_target_distance_m))
            twin.tick(now)
        cpu_start = time.thread_time_ns()
        t0 = clock()
        goal = goal_from_target(msg, now, core.params.max_target_distance_m)
        t1 = clock()
        core.accept(goal)
        core.tick(now)
        parts["convert target"].append(t1 - t0)
        parts["tick"].append(clock() - t1)
        cpu_time += time.thread_time_ns() - cpu_start
        if loop is not None:
            loop.sleep()
    cpu_us = cpu_time / ticks / 1e3
    return {name: np.array(v) / 1e3 for name, v in parts.items()}, cpu_us


def main(
    seconds: Annotated[float, typer.Option(help="Simulated seconds to run.")] = 3.0,
    paced: Annotated[
        bool, typer.Option(help="One tick per 1 kHz period, as the node runs them.")
    ] = False,
    warm_twin: Annotated[
        bool,
        typer.Option(
            help="Tick an identical second core just before each measured "
            "tick (untimed): the measured one then runs with warm caches."
        ),
    ] = False,
    ik: Annotated[str, typer.Option(help="The IK step: qp or dls.")] = "qp",
) -> None:
    """Print the cost of the control tick and its parts."""
    parts, cpu_us = measure(seconds, paced, warm_twin, ik)
    for name, us in parts.items():
        p50, p99 = np.percentile(us, [50, 99])
        print(f"{name:>15}: p50 {p50:7.1f} µs   p99 {p99:7.1f} µs")
    print(f"{'CPU':>15}: {cpu_us:.1f} µs per conversion + tick")


if __name__ == "__main__":
    typer.run(main)
