"""teleop.idle_poll: pollers that keep the CPUs from idling without taking CPU from anyone."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import time

import psutil
import pytest

from teleop.idle_poll import CPU_DMA_LATENCY, IdlePollers

pytestmark = pytest.mark.skipif(
    not hasattr(os, "SCHED_IDLE"), reason="needs Linux scheduling classes"
)


def wait_for(predicate, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def polled_beside_a_busy_second(pollers: IdlePollers, cpu: int, own_session: bool) -> float:
    """CPU time [s] the (polling) ``pollers`` take while a process busy on ``cpu`` runs for 1 s
    (``own_session``: in a session, an autogroup, of its own)."""
    busy = (
        f"import os, time; os.sched_setaffinity(0, {{{cpu}}}); end = time.monotonic() + 1.0\n"
        "while time.monotonic() < end: pass"
    )
    assert wait_for(lambda: os.sched_getscheduler(pollers.procs[0].pid) == os.SCHED_IDLE)
    before = pollers.cpu_seconds()
    subprocess.run([sys.executable, "-c", busy], check=True, start_new_session=own_session)
    return pollers.cpu_seconds() - before


def test_one_sched_idle_poller_per_cpu_while_held():
    with IdlePollers() as pollers:
        procs = list(pollers.procs)
        assert len(procs) == len(os.sched_getaffinity(0))
        assert wait_for(lambda: all(os.sched_getscheduler(p.pid) == os.SCHED_IDLE for p in procs))
        assert sorted(next(iter(os.sched_getaffinity(p.pid))) for p in procs) == pollers.cpus
        assert all(len(os.sched_getaffinity(p.pid)) == 1 for p in procs)
        time.sleep(0.3)
        assert pollers.cpu_seconds() > 0.0
    assert all(p.poll() is not None for p in procs)
    summary = pollers.summary()
    assert summary["cpus"] == pollers.cpus and summary["cpu_percent"] > 0.0


@pytest.mark.skipif(not os.access(CPU_DMA_LATENCY, os.W_OK), reason="PM QoS needs root")
def test_pm_qos_latency_zero_only_while_held():
    def current_us() -> int:
        with open(CPU_DMA_LATENCY, "rb") as f:
            return struct.unpack("i", f.read(4))[0]

    before = current_us()
    with IdlePollers() as pollers:
        assert pollers.pm_qos_held and current_us() == 0
    assert current_us() == before


@pytest.mark.parametrize("own_session", [False, True], ids=["same-session", "own-session"])
def test_a_poller_takes_nothing_from_a_busy_process_on_its_cpu(own_session):
    # own_session: the busy process in a session (autogroup) of its own, as every service of a
    # stack is; SCHED_IDLE alone ranks the poller only within its own group, and there the poller
    # took about half of the CPU (0.5-0.7 s of this second) until the pollers left the fair
    # competition between groups too
    cpu = min(os.sched_getaffinity(0))
    with IdlePollers({cpu}) as pollers:
        polled = polled_beside_a_busy_second(pollers, cpu, own_session)
    # SCHED_IDLE weighs 3 against 1024 for a nice-0 task (15 at nice 19): over the busy second the
    # poller gets a few ms (a poller of the busy process's own class would get about half of it)
    assert polled < 0.3


def test_the_pollers_leave_the_competition_between_scheduling_groups_and_clean_up():
    with IdlePollers() as pollers:
        pids = [p.pid for p in pollers.procs]
        group = pollers._cgroup
        if pollers.isolation == "cgroup cpu.idle":
            assert (group / "cpu.idle").read_text().strip() == "1"
            assert sorted(int(v) for v in (group / "cgroup.procs").read_text().split()) == sorted(
                pids
            )
        elif pollers.isolation.startswith("autogroup"):
            assert all(open(f"/proc/{pid}/autogroup").read().split()[-1] == "19" for pid in pids)
        assert (
            pollers.isolation in pollers.describe()
            and pollers.summary()["isolation"] == pollers.isolation
        )
    if group is not None:
        assert not group.exists()  # the cgroup goes with the last of its pollers


def test_a_poller_stops_when_its_holder_dies():
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import os, subprocess, sys, time\n"
            "body = 'from teleop.idle_poll import "
            "poll_forever; poll_forever(0, %d)' % os.getpid()\n"
            "p = subprocess.Popen([sys.executable, '-c', body])\n"
            "print(p.pid, flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    poller = int(holder.stdout.readline())
    assert wait_for(lambda: os.sched_getscheduler(poller) == os.SCHED_IDLE)  # polling
    holder.kill()
    holder.wait()

    def gone() -> bool:
        try:
            return psutil.Process(poller).status() == psutil.STATUS_ZOMBIE  # exited, not yet reaped
        except psutil.NoSuchProcess:
            return True

    assert wait_for(gone)


def test_without_an_idle_cgroup_the_pollers_own_autogroups_weigh_least(monkeypatch):
    import teleop.idle_poll as idle_poll

    monkeypatch.setattr(idle_poll, "idle_cgroup", lambda: None)  # e.g. not root
    cpu = min(os.sched_getaffinity(0))
    with IdlePollers({cpu}) as pollers:
        if pollers.isolation == "none":
            pytest.skip("no autogroups here (a non-root cgroup or a kernel without them)")
        assert pollers.isolation == "autogroup nice 19"
        assert open(f"/proc/{pollers.procs[0].pid}/autogroup").read().split()[-1] == "19"
        polled = polled_beside_a_busy_second(pollers, cpu, own_session=True)
    assert polled < 0.3  # weight 15 against the busy process's group's 1024
