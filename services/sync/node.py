"""Zenoh adapter of the synchroniser: subscriptions in, RobotTarget at 1 kHz out."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
import zenoh

from common.cli import DEFAULT, SessionOpt
from common.counters import Counters
from common.params import load_params, param_help
from common.percentiles import PercentileWindow
from common.rate import RateLoop
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.messages import ArmIncrement, Command, GripState, RobotState, RobotTarget
from services.sync.params import SyncParams
from services.sync.smoother import FILTERS
from services.sync.synchroniser import Synchroniser

CHECK_RATE_HZ = 250.0  # Algorithm 1, Host 2, Thread_Receive
CONTROL_RATE_HZ = 1000.0  # Algorithm 1, Host 2, Thread_Control
#: The control ticks lie on the host's monotonic millisecond grid at this phase [s]; the robot
#: ticks RobotParams.control_phase_s later, when the target published here has arrived.
CONTROL_PHASE_S = 0.0
#: Messages per input key a polled subscription holds between two control ticks: a burst after
#: a link stall must not overwrite (uncounted) increments the stream bookkeeping has to see.
INPUT_QUEUE = 256
#: The synchroniser's counters (``increments_<verdict>`` of its stream) and the node's.
COUNTERS = Counters(
    fault=["non_finite", "grip_stale_episodes"],
    link=["increments_lost", "increments_late", "increments_early"],
    count=["increments_*", "commands", "releases", "engages", "engaged", "targets_published"],
)


class SyncNode:
    """Wires a Synchroniser to the bus and runs its check and control loops."""

    def __init__(self, ctx: ServiceContext, synchroniser: Synchroniser):
        self._ctx = ctx
        self.sync = synchroniser
        self._session = ctx.keys.session
        self._pub = ctx.bus.publisher(ctx.keys.robot_target)
        self._seq = 0
        self._control_us = PercentileWindow()
        self._check_us = PercentileWindow()
        bus, keys = ctx.bus, ctx.keys
        # The inputs wait in polled subscriptions that the control loop drains at the start of
        # each tick (Algorithm 1: the check takes the data); an increment or a command is then
        # checked at once: waiting for the 250 Hz check loop would add 2 ms on average (4 ms at
        # worst) to every increment's way to the robot. The check loop still checks every 4 ms
        # (commands latching on a later RobotState, faults). No Python runs per arrival on a
        # zenoh thread, which (at normal priority, holding the GIL and the synchroniser's lock)
        # would keep the 1 kHz loop waiting whenever another process preempted it.
        self._increments = bus.polled(keys.arm_increment, ArmIncrement, capacity=INPUT_QUEUE)
        self._commands = bus.polled(keys.command, Command, capacity=INPUT_QUEUE)
        self._states = bus.polled(keys.robot_state, RobotState, capacity=INPUT_QUEUE)
        self._grips = bus.polled(keys.grip, GripState, capacity=INPUT_QUEUE)
        # Liveliness sees the robot process die at once (the seq check in set_robot_state only
        # when a new one publishes): the clutch opens before a restarted robot can follow.
        self._robot_token = ctx.session.liveliness().declare_subscriber(
            keys.alive("robot"), self._on_robot_token
        )
        ctx.add_counters(self._counters, COUNTERS)
        ctx.report_status(lambda: synchroniser.status(time.time_ns()))
        ctx.add_timing("control_tick", self._control_us)
        ctx.add_timing("check", self._check_us)
        check = ctx.rate_loop("check", CHECK_RATE_HZ)
        control = ctx.rate_loop("control", CONTROL_RATE_HZ, realtime=True, phase_s=CONTROL_PHASE_S)
        ctx.spawn("check", lambda: self._run_check(check))
        ctx.spawn("control", lambda: self._run_control(control))

    def _take_inputs(self) -> None:
        """Hand what arrived since the last tick to the synchroniser; check at once if it was an
        increment or a command."""
        sync, now = self.sync, time.time_ns()
        for state in self._states.drain():
            sync.set_robot_state(state)
        for grip in self._grips.drain():
            sync.set_grip(grip, now)
        pushed = False
        for command in self._commands.drain():
            sync.push_command(command, now)
            pushed = True
        for increment in self._increments.drain():
            sync.push_increment(increment, now)
            pushed = True
        if pushed:
            sync.check()

    def _on_robot_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._ctx.log.warning("the robot's liveliness token is gone: opening the clutch")
            self.sync.robot_lost("robot lost", time.time_ns())

    def _counters(self) -> dict[str, int]:
        out = self.sync.counters()
        out["targets_published"] = self._seq
        return out

    def _run_check(self, loop: RateLoop) -> None:
        while self._ctx.running:
            loop.sleep()
            t0 = time.perf_counter_ns()
            self.sync.check()
            self._check_us.add((time.perf_counter_ns() - t0) / 1e3)

    def _run_control(self, loop: RateLoop) -> None:
        # No logging here: this loop runs every millisecond. One message object is refilled each
        # tick: validating a new RobotTarget costs about as much as the rest of the tick, and the
        # fields are already checked (finite floats, from the Synchroniser); put encodes at once.
        sync, put, timings = self.sync, self._pub.put, self._control_us
        msg = RobotTarget(
            session=self._session,
            seq=0,
            source_ts_ns=0,
            position_m=(0.0, 0.0, 0.0),
            quaternion=(1.0, 0.0, 0.0, 0.0),
            gripper_closed=False,
            engaged=False,
        )
        while self._ctx.running:
            loop.sleep()
            t0 = time.perf_counter_ns()
            self._take_inputs()
            target = sync.control(time.time_ns())
            if target is not None:
                msg.seq = self._seq
                msg.position_m, msg.quaternion = target.position_m, target.quaternion
                msg.gripper_closed, msg.engaged = target.gripper_closed, target.engaged
                msg.source_ts_ns = target.source_ts_ns
                put(msg)
                self._seq += 1
            timings.add((time.perf_counter_ns() - t0) / 1e3)


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="JSON or YAML file overriding SyncParams fields (teleop params sync).",
        ),
    ] = None,
    filter: Annotated[
        str | None, typer.Option("--filter", help=param_help(SyncParams, "filter"))
    ] = None,
    scale: Annotated[float | None, typer.Option(help=param_help(SyncParams, "scale"))] = None,
    window: Annotated[int | None, typer.Option(help=param_help(SyncParams, "window"))] = None,
) -> None:
    """Synchronise the 50 Hz arm increments into a 1 kHz robot target (paper Host 2)."""
    if filter is not None and filter not in FILTERS:
        raise typer.BadParameter(
            f"unknown filter {filter!r}: choose {' or '.join(FILTERS)}", param_hint="--filter"
        )
    p = load_params(SyncParams, params, filter=filter, scale=scale, window=window)
    with ServiceContext("sync", zconf, session, realtime_io=True) as ctx:
        SyncNode(ctx, p.synchroniser())
        ctx.log.info(
            "filter %s, scale %g, window %d: publishing %s at %.0f Hz",
            p.filter,
            p.scale,
            p.window,
            ctx.keys.robot_target,
            CONTROL_RATE_HZ,
        )
        ctx.run_until_stopped()
