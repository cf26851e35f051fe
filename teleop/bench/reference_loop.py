"""A bare 1 kHz loop beside the stack: the period jitter this host allows a loop that does nothing.

``teleop bench latency`` runs it as its own process, with the services' :class:`common.rate.RateLoop`
under the same SCHED_FIFO priority as their 1 kHz loops, so its figures and the sync's and the
robot's are measured alike over the same seconds: what the machine (its other processes, the
hypervisor's steal, the kernel's timer slack) costs any loop, apart from what our loops' work adds.

``python -m teleop.bench.reference_loop SECONDS`` prints one JSON line per second: the epoch time
[ns] at the end of that second and its :class:`schemas.messages.LoopStats`. It stops early on
SIGTERM or SIGINT, after the line of the second under way.
"""

from __future__ import annotations

import json
import signal
import sys
import time

from common.rate import RateLoop

RATE_HZ = 1000.0


def run(duration_s: float, out=sys.stdout) -> None:
    """Loop at 1 kHz for ``duration_s``, one stats line per second to ``out``."""
    stop = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.append(True))
    loop = RateLoop(RATE_HZ, realtime=True)
    end = time.monotonic() + duration_s
    ticks = 0
    while time.monotonic() < end and not stop:
        loop.sleep()
        ticks += 1
        if ticks % int(RATE_HZ) == 0:  # in the loop's own thread: one period a second ~50 µs longer, 0.1 % of them
            out.write(json.dumps({"t_ns": time.time_ns(), **loop.stats().model_dump()}) + "\n")
            out.flush()


if __name__ == "__main__":
    run(float(sys.argv[1]))
