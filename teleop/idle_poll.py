"""Keep the CPUs from going idle, so the 1 kHz loops do not pay for waking them up (opt-in).

A CPU with nothing to run halts; the next timer wake-up of a loop then waits for it to resume, and
in a virtual machine a halted vCPU is handed back to the hypervisor, which runs other guests on it
meanwhile. Real-time setups forbid deep idle states for this (``idle=poll`` on the kernel command
line, or holding ``/dev/cpu_dma_latency`` at 0 through PM QoS, as cyclictest does).
:class:`IdlePollers` does both from user space, for as long as it is held:

- it writes 0 to ``/dev/cpu_dma_latency`` and keeps the file open (root only; on hardware with a
  cpuidle driver this keeps every core out of its deep C-states);
- it starts one busy-polling process per CPU under ``SCHED_IDLE``: the lowest scheduling class,
  which any other runnable thread preempts at once, so the pollers take only time nobody else
  wants, and a CPU never halts. This is what works where there is no cpuidle driver to ask
  (this Firecracker VM: ``/sys/devices/system/cpu/cpuidle/current_driver`` is ``none``).

The cost is the whole machine showing 100 % busy (and its power). ``teleop up --poll-idle`` and
``teleop bench latency --poll-idle`` hold it for a run and report the pollers' CPU apart;
``teleop poll-idle`` holds it until Ctrl-C, for services started by hand (or the opt-in
``idle-poll`` container: ``docker-compose --profile realtime up``).
"""

from __future__ import annotations

import ctypes
import os
import signal
import struct
import subprocess
import sys
import time
from contextlib import contextmanager
from typing import TYPE_CHECKING, Iterator

import psutil

if TYPE_CHECKING:  # the pollers import this module: keep their start light
    from rich.console import Console

#: PM QoS interface: a process that holds it open with a 32-bit value caps the CPUs' wake-up latency [µs].
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
PR_SET_PDEATHSIG = 1  # linux/prctl.h


def poll_forever(cpu: int, parent: int) -> None:
    """Busy-poll on ``cpu`` under SCHED_IDLE until killed or process ``parent`` is gone (the poller
    process's body: a poller whose holder died must not poll on for ever)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # Ctrl-C on the group: end quietly
    # the kernel kills us with the parent (a poll of getppid() would need CPU time that a busy
    # machine never gives a SCHED_IDLE process)
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # it died before that
        return
    os.sched_setaffinity(0, {cpu})
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    while True:
        pass


def process_cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far [s] (0.0 once it is gone)."""
    try:
        t = psutil.Process(pid).cpu_times()
    except psutil.Error:
        return 0.0
    return t.user + t.system


class IdlePollers:
    """One SCHED_IDLE poller per allowed CPU and a zero PM QoS latency request, while held.

    The pollers die with the thread that entered the context (PR_SET_PDEATHSIG), so a holder
    killed without cleanup leaves none behind: enter it from a thread that outlives its use.
    """

    def __init__(self, cpus: set[int] | None = None):
        self.cpus = sorted(cpus if cpus is not None else os.sched_getaffinity(0))
        self.procs: list[subprocess.Popen] = []
        self.pm_qos_held = False
        self._pm_qos = None
        self._cpu_s = 0.0
        self._start = 0.0
        self._elapsed_s: float | None = None

    def __enter__(self) -> IdlePollers:
        try:
            self._pm_qos = open(CPU_DMA_LATENCY, "wb", buffering=0)
            self._pm_qos.write(struct.pack("i", 0))
            self.pm_qos_held = True
        except OSError:  # not root, or no such device: the pollers alone
            self._pm_qos = None
        body = "from teleop.idle_poll import poll_forever; poll_forever({}, {})"
        self.procs = [subprocess.Popen([sys.executable, "-c", body.format(c, os.getpid())]) for c in self.cpus]
        self._start = time.monotonic()
        return self

    def cpu_seconds(self) -> float:
        """CPU time the pollers have taken since they started [s] (what nobody else wanted)."""
        return self._cpu_s + sum(process_cpu_seconds(p.pid) for p in self.procs)

    def __exit__(self, *exc) -> None:
        self._cpu_s = self.cpu_seconds()
        self._elapsed_s = time.monotonic() - self._start
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()
        self.procs = []
        if self._pm_qos is not None:
            self._pm_qos.close()  # closing the file withdraws the request
            self._pm_qos = None

    def describe(self) -> str:
        """One line for the console: what is held, and that the machine will look fully busy."""
        return (f"polling CPUs {self.cpus} under SCHED_IDLE (PM QoS latency 0 held: {self.pm_qos_held}); "
                "the machine shows 100 % busy meanwhile")

    def summary(self) -> dict:
        """CPUs polled, whether the PM QoS request was held, and the pollers' CPU while held [% of one core]."""
        seconds = self._elapsed_s if self._elapsed_s is not None else time.monotonic() - self._start
        return {"cpus": self.cpus, "pm_qos_held": self.pm_qos_held,
                "cpu_percent": 100.0 * self.cpu_seconds() / max(seconds, 1e-9)}


@contextmanager
def idle_polling(enabled: bool, console: Console) -> Iterator[IdlePollers | None]:
    """:class:`IdlePollers` held for the block and said so on ``console`` if ``enabled`` (``--poll-idle``);
    else nothing (None)."""
    if not enabled:
        yield None
        return
    with IdlePollers() as pollers:
        console.print(pollers.describe())
        yield pollers


def poll_idle() -> None:
    """Keep every CPU from idling until Ctrl-C, for services started by hand or as containers."""
    with IdlePollers() as pollers:
        print(f"{pollers.describe()}; Ctrl-C to stop", flush=True)
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
        try:
            signal.pause()
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    poll_idle()
