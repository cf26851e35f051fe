"""A franky-sim server process for the tests of the robot service's franka backend."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

from sim.franky_server import free_loopback_host, wait_serving

#: The robot service's options per backend, beyond the session flags (franka: plus --robot-ip).
BACKENDS = ("mujoco", "franka")


@contextlib.contextmanager
def robot_backend_args(backend: str, log_dir: Path):
    """The robot service's ``--backend`` options; for franka,
    with a simulated FR3 serving meanwhile."""
    if backend == "mujoco":
        yield []
        return
    host = free_loopback_host()
    with open(log_dir / "franky-sim.log", "w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim.franky_server", "--hostname", host],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            wait_serving(host, proc)
            yield ["--backend", "franka", "--robot-ip", host]
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
