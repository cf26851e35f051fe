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

``SCHED_IDLE`` ranks a thread only against the threads of its own scheduling group, though: with
autogroups (one per session, the kernel's default) or one cgroup per container, a poller's group
competes with every other group as an equal, and a normal-priority thread of another session
can then wait seconds on a polled CPU (docs/realtime.md). So the pollers also leave the fair
competition at the level of groups: they join a cgroup marked ``cpu.idle`` (the group itself
scheduled as ``SCHED_IDLE``; root, a writable cpu controller), or else each gets its own session and
autogroup at nice 19 (weight 15 against 1024), and :attr:`IdlePollers.isolation` says which. A
container is a cgroup of its own that it usually cannot change from inside (and an autogroup's nice
counts only in the host's root cgroup, which a container's namespace can look like): there the
container's CPU weight does it (``cpu_shares: 2`` for
the ``idle-poll`` container in docker-compose.yml).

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
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import psutil

if TYPE_CHECKING:  # the pollers import this module: keep their start light
    from rich.console import Console

#: PM QoS interface: a process that holds it open with
#: a 32-bit value caps the CPUs' wake-up latency [µs].
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
PR_SET_PDEATHSIG = 1  # linux/prctl.h
#: Name of the cgroup (under this process's cpu cgroup) that the pollers join, marked ``cpu.idle``.
IDLE_CGROUP = "teleop-idle-poll"
#: Nice value of each poller's own autogroup where no idle cgroup can be made
#: (19: the lowest weight).
AUTOGROUP_NICE = 19


def poll_forever(cpu: int, parent: int) -> None:
    """Busy-poll on ``cpu`` under SCHED_IDLE until killed or process ``parent`` is gone (the poller
    process's body: a poller whose holder died must not poll on for ever)."""
    signal.signal(
        signal.SIGINT, signal.SIG_DFL
    )  # a Ctrl-C that reaches it (run by hand): end quietly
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


def cpu_cgroups() -> list[tuple[Path, str]]:
    """This process's cgroups that hold the cpu controller:
    (directory, path inside the hierarchy)."""
    out = []
    for line in Path("/proc/self/cgroup").read_text().splitlines():
        _, controllers, path = line.split(":", 2)
        if controllers == "" and Path("/sys/fs/cgroup/cgroup.controllers").exists():  # v2
            out.append((Path("/sys/fs/cgroup") / path.lstrip("/"), path))
        elif "cpu" in controllers.split(
            ","
        ):  # v1: mounted by its controller list, e.g. cpu,cpuacct
            out.append((Path("/sys/fs/cgroup") / controllers / path.lstrip("/"), path))
    return out


def idle_cgroup() -> Path | None:
    """A child of this process's cpu cgroup marked ``cpu.idle`` (created if needed), or None where
    that cannot be done (not root, no cpu controller, a cgroup v2 subtree without it)."""
    for base, _ in cpu_cgroups():
        group = base / IDLE_CGROUP
        try:
            group.mkdir(exist_ok=True)
        except OSError:
            continue
        try:
            (group / "cpu.idle").write_text("1")
        except OSError:  # e.g. cgroup v2 without the cpu controller in this subtree
            try:
                group.rmdir()
            except OSError:
                pass
            continue
        return group
    return None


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
        #: How the pollers are kept from competing with other scheduling groups (module doc):
        #: "cgroup cpu.idle", "autogroup nice 19" or "none".
        self.isolation = "none"
        self._cgroup: Path | None = None

    def __enter__(self) -> IdlePollers:
        try:
            self._pm_qos = open(CPU_DMA_LATENCY, "wb", buffering=0)
            self._pm_qos.write(struct.pack("i", 0))
            self.pm_qos_held = True
        except OSError:  # not root, or no such device: the pollers alone
            self._pm_qos = None
        body = "from teleop.idle_poll import poll_forever; poll_forever({}, {})"
        # own sessions: the autogroup fallback needs one per poller, and Ctrl-C on the holder's
        # terminal no longer reaches them (the holder stops them, or PR_SET_PDEATHSIG does)
        self.procs = [
            subprocess.Popen(
                [sys.executable, "-c", body.format(c, os.getpid())], start_new_session=True
            )
            for c in self.cpus
        ]
        self._isolate()
        self._start = time.monotonic()
        return self

    def _isolate(self) -> None:
        self._cgroup = idle_cgroup()  # removed in __exit__ whatever happens here
        if self._cgroup is not None:
            try:
                for p in self.procs:
                    (self._cgroup / "cgroup.procs").write_text(str(p.pid))
                self.isolation = "cgroup cpu.idle"
                return
            except OSError:
                pass
        if any(path != "/" for _, path in cpu_cgroups()):
            # autogroups apply to the root cgroup only: in a container, give the container the
            # lowest CPU weight instead (docker-compose.yml: cpu_shares)
            self.isolation = "none"
            return
        try:
            for p in self.procs:
                Path(f"/proc/{p.pid}/autogroup").write_text(str(AUTOGROUP_NICE))
            self.isolation = f"autogroup nice {AUTOGROUP_NICE}"
        except OSError:  # a kernel without autogroups: SCHED_IDLE alone
            self.isolation = "none"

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
        if self._cgroup is not None:
            try:
                self._cgroup.rmdir()
            except OSError:  # another holder's pollers are still in it
                pass
            self._cgroup = None
        if self._pm_qos is not None:
            self._pm_qos.close()  # closing the file withdraws the request
            self._pm_qos = None

    def describe(self) -> str:
        """One line for the console: what is held, and that the machine will look fully busy."""
        return (
            f"polling CPUs {self.cpus} under SCHED_IDLE, isolated by {self.isolation} "
            f"(PM QoS latency 0 held: {self.pm_qos_held}); the machine shows 100 % busy meanwhile"
        )

    def summary(self) -> dict:
        """CPUs polled, whether the PM QoS request was held,
        and the pollers' CPU while held [% of one core]."""
        seconds = self._elapsed_s if self._elapsed_s is not None else time.monotonic() - self._start
        return {
            "cpus": self.cpus,
            "pm_qos_held": self.pm_qos_held,
            "isolation": self.isolation,
            "cpu_percent": 100.0 * self.cpu_seconds() / max(seconds, 1e-9),
        }


@contextmanager
def idle_polling(enabled: bool, console: Console) -> Iterator[IdlePollers | None]:
    """:class:`IdlePollers` held for the block and said so on ``console`` if ``enabled``
    (``--poll-idle``); else nothing (None)."""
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
