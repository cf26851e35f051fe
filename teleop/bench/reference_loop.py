"""A bare 1 kHz loop beside the stack: the period jitter this host allows a loop that does nothing.

``teleop bench latency`` runs one per CPU as its own process, pinned to that CPU, with the
services' :class:`common.rate.RateLoop` under SCHED_FIFO one step above their 1 kHz loops: none
of our loops can delay it, so what it loses in a second is what the host took from that CPU then
(its other processes, the hypervisor's steal, the kernel's timer slack), and a bad second of one
of our loops is the host's where some CPU's bare loop had one too. It ticks in the gap between
our loops' ticks on the host's millisecond grid (the sync's at 0, the robot's at 0.8 ms and
0.1-0.3 ms long), so on time it preempts neither.

``python -m teleop.bench.reference_loop SECONDS [CPU]`` prints one JSON line per second: the epoch
time [ns] at the end of that second and its :class:`schemas.messages.LoopStats`. It stops early on
SIGTERM or SIGINT, after the line of the second under way.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

from common.rate import REALTIME_PRIORITY, RateLoop, request_realtime

RATE_HZ = 1000.0
#: SCHED_FIFO priority: above the services' loops, which would otherwise hold it up while they tick
PRIORITY = REALTIME_PRIORITY + 1
#: Where in each period of CLOCK_MONOTONIC it ticks [s]: between the sync's and the robot's ticks
PHASE_S = 0.45e-3


def run(duration_s: float, cpu: int | None = None, out=sys.stdout) -> None:
    """Loop at 1 kHz for ``duration_s`` (on ``cpu`` only, if given),
    one stats line per second to ``out``."""
    stop = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.append(True))
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    request_realtime(PRIORITY)
    loop = RateLoop(RATE_HZ, phase_s=PHASE_S)
    end = time.monotonic() + duration_s
    ticks = 0
    while time.monotonic() < end and not stop:
        loop.sleep()
        ticks += 1
        if (
            ticks % int(RATE_HZ) == 0
        ):  # in the loop's own thread: one period a second ~50 µs longer, 0.1 % of them
            out.write(json.dumps({"t_ns": time.time_ns(), **loop.stats().model_dump()}) + "\n")
            out.flush()


if __name__ == "__main__":
    run(float(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else None)
