"""A simulated Franka FR3 behind libfranka's network protocol (franky-sim), for the franka backend.

``python -m sim.franky_server --hostname 127.0.0.1`` serves one MuJoCo FR3 with its hand where a
real robot's FCI address would be: a ``franky.Robot`` (libfranka) cannot tell it from hardware, so
the robot bridge's franka backend runs unchanged against it (tests, benches, ``teleop up
--backend franka``).

Why not franky-sim's own ``franky-sim`` command: its loop sleeps 1 ms after each step's work, so a
step that costs 0.3-1 ms of Python (on a loaded 2-core host: measured 0.3-0.7x real time) runs the
robot's clock behind the wall clock, and a teleoperated arm then lags its operator. Here the loop
keeps absolute 1 ms deadlines (``common.rate.RateLoop``, catching up after a late step, SCHED_FIFO
where permitted, as the robot's own controller has a core to itself), so the simulated robot's time
is the wall clock's on average.

The reflexes of a real arm are not simulated by franky-sim (its error flags are always clear). One
is, here, for tests of the error path: ``--reflex-z-min M`` is a Cartesian limit like the ones the
FR3's safety configuration sets: when the flange crosses below z = M [m, base frame] while a motion
runs, the motion is aborted with a reflex (``cartesian_position_limits_violation`` in the robot
state's errors, robot mode Reflex) and the arm holds until an automatic error recovery
(``franky.Robot.recover_from_errors``); recovered below the limit, it may move out.
"""

from __future__ import annotations

import argparse
import logging
import os
import random
import select
import signal
import socket
import sys
import threading
import time

from common.rate import RateLoop

log = logging.getLogger("franky_server")

#: TCP ports of a Franka's FCI: the robot's commands, and the gripper's.
ROBOT_PORT, GRIPPER_PORT = 1337, 1338
#: Index of ``cartesian_position_limits_violation`` in libfranka's ``franka::Errors``
#: (the state's 41 flags).
CARTESIAN_POSITION_LIMITS_VIOLATION = 1
READY_LINE = "franky-sim serving"
#: How long a step waits for the client's answer to the state it sent [s] (a real arm: the cycle).
COMMAND_WAIT_S = 0.001


def _bindable(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_loopback_host() -> str:
    """A loopback address 127.x.y.z whose FCI ports are free: one simulated robot per address, so
    runs beside each other (other stacks, tests) never reach each other's robot."""
    rng = random.SystemRandom()
    for _ in range(100):
        host = f"127.{rng.randrange(1, 255)}.{rng.randrange(0, 256)}.{rng.randrange(1, 255)}"
        if _bindable(host, ROBOT_PORT) and _bindable(host, GRIPPER_PORT):
            return host
    raise RuntimeError("no loopback address with free FCI ports")


def wait_serving(host: str, proc, timeout_s: float = 60.0) -> None:
    """Block until the server process ``proc`` (a Popen) listens on ``host``;
    RuntimeError if it exits.

    Polled by binding the port, not by connecting: a connection would be a client to the server."""
    deadline = time.monotonic() + timeout_s
    while _bindable(host, ROBOT_PORT):
        if proc.poll() is not None:
            raise RuntimeError(
                f"franky-sim server exited with code {proc.returncode} before serving on {host}"
            )
        if time.monotonic() > deadline:
            raise TimeoutError(f"franky-sim server not serving on {host} after {timeout_s:.0f} s")
        time.sleep(0.1)


#: Height above the reflex floor at which it is armed again after the flange went below [m].
REARM_M = 0.005


def _reflex_server_class():
    """FrankaRobotServer with one simulated reflex: a Cartesian floor
    (see the module's docstring)."""
    import numpy as np
    from franky_sim import FrankaRobotServer
    from franky_sim.franka_robot_protocol import MoveStatus, RobotCommand, RobotMode
    from franky_sim.franka_server import BaseCommand

    class ReflexRobotServer(FrankaRobotServer):
        z_min_m: float | None = None
        in_reflex = False
        _above = True  # the flange was above the floor at the last step

        def _post_process_commands(self):
            if self.in_reflex:
                self.stop_motion(send_preemption_signal=False)
            elif self.z_min_m is not None and self.current_motion_id and self._crossed_floor():
                motion_id = self.current_motion_id
                self.in_reflex = True
                self.stop_motion(send_preemption_signal=False)
                BaseCommand.send_response(
                    self._tcp_socket, RobotCommand.kMove, motion_id, MoveStatus.kReflexAborted
                )
                log.warning(
                    "reflex: flange below z = %.3f m, motion %d aborted", self.z_min_m, motion_id
                )
            super()._post_process_commands()

        def _crossed_floor(self) -> bool:
            """The flange went below the floor in this step (an arm recovered below it may move
            out; the floor is armed again once the flange is REARM_M above it, so an arm resting
            at the floor after a recovery does not trip it again by sagging a fraction of a mm)."""
            above = self._above
            self._above = self._flange_z_m() >= self.z_min_m + (0.0 if above else REARM_M)
            return above and not self._above

        def _flange_z_m(self) -> float:
            state = self.robot.state
            o_t_ee = np.array(state.O_T_EE).reshape(4, 4, order="F")
            f_t_ee = np.array(state.F_T_EE).reshape(4, 4, order="F")
            return float((o_t_ee @ np.linalg.inv(f_t_ee))[2, 3])

        @property
        def robot_state(self):
            state = super().robot_state
            if not self.in_reflex:
                return state
            errors = tuple(i == CARTESIAN_POSITION_LIMITS_VIOLATION for i in range(41))
            return state.replace(
                robot_mode=RobotMode.kReflex,
                current_errors=errors,
                last_motion_errors=errors,
                reflex_reason=errors,
            )

        def start_motion(self, *args, **kwargs):
            super().start_motion(*args, **kwargs)
            if self.in_reflex:  # a real arm refuses to move until its errors are recovered
                motion_id = self.current_motion_id
                self.stop_motion(send_preemption_signal=False)
                BaseCommand.send_response(
                    self._tcp_socket, RobotCommand.kMove, motion_id, MoveStatus.kReflexAborted
                )

    return ReflexRobotServer


def serve(hostname: str, reflex_z_min_m: float | None, stop: threading.Event, ready=None) -> None:
    """Run the simulated robot on ``hostname``
    (ports 1337/1338 as a real FCI) until ``stop`` is set."""
    from franky_sim import SimulationServer
    from franky_sim.franka_robot_protocol import RobotCommand
    from franky_sim.mujoco_simulator import MujocoSimulator

    server_class = _reflex_server_class()
    with MujocoSimulator(enable_visualization=False) as sim:
        arm = sim.add_robot()
        server = SimulationServer(sim, hostname_candidates=[hostname])
        # SimulationServer builds its FrankaRobotServers in init(); build ours instead
        robot_server = server_class(arm, [hostname])
        robot_server.z_min_m = reflex_z_min_m
        recovery = robot_server._FrankaServer__command_class_map[
            RobotCommand.kAutomaticErrorRecovery
        ]

        class Recovery(recovery):
            def handle(self, srv):
                if srv.in_reflex:
                    log.warning("automatic error recovery: reflex cleared")
                srv.in_reflex = False
                super().handle(srv)

        robot_server._FrankaServer__command_class_map[RobotCommand.kAutomaticErrorRecovery] = (
            Recovery
        )
        robot_server.init()
        server.robot_servers.append(robot_server)
        sim.start()
        try:
            if ready is not None:
                ready(arm.hostname)
            loop = RateLoop(1000.0, realtime=True)
            parent, tick, late, waited = os.getppid(), 0, 0, 0
            while not stop.is_set():
                robot_server.process_commands()
                sim.step()
                robot_server.send_state()
                udp = robot_server._FrankaServer__udp_socket
                if udp is not None and robot_server.current_motion_id:
                    waited += 1
                    # A real arm's controller gives the client the cycle to answer each state. A
                    # step taken before the answer is there applies the previous command again: a
                    # delay in a stiff, damped torque loop, which a real arm would not have.
                    late += not select.select([udp], [], [], COMMAND_WAIT_S)[0]
                loop.sleep()
                tick += 1
                if (
                    tick % 1000 == 0 and os.getppid() != parent
                ):  # whoever started us is gone: so is the robot
                    break
                if tick % 10_000 == 0 and late:
                    log.warning(
                        "the client answered %d of %d states later than %.1f ms (last 10 s)",
                        late,
                        waited,
                        COMMAND_WAIT_S * 1e3,
                    )
                    late = waited = 0
        finally:
            server.cleanup()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--hostname", default="127.0.0.1", help="address to serve on (a loopback one)"
    )
    parser.add_argument(
        "--reflex-z-min",
        type=float,
        default=None,
        metavar="M",
        help="simulate a Cartesian reflex when the flange goes below z = M [m, base frame]",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    logging.getLogger("numba").setLevel(logging.WARNING)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    serve(
        args.hostname,
        args.reflex_z_min,
        stop,
        ready=lambda host: print(f"{READY_LINE} on {host}", flush=True),
    )


if __name__ == "__main__":
    sys.exit(main())
