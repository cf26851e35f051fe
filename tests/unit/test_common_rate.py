"""RateLoop: absolute deadlines, statistics, and the real-time request."""

import threading
from pathlib import Path

from common.rate import RateLoop, request_realtime

REPO = Path(__file__).resolve().parents[2]


def test_loop_keeps_its_rate_on_average_and_reports_stats():
    loop = RateLoop(500)
    for _ in range(200):
        loop.sleep()
    stats = loop.stats()
    assert stats.ticks == 199
    assert 400 < stats.rate_hz < 600  # loose: behaviour, not timing (benchmarks measure timing)
    assert loop.stats().ticks == 199 and loop.stats().rate_hz == 0.0  # stats() resets the window


def test_realtime_can_be_disabled_by_environment(monkeypatch):
    monkeypatch.setenv("TELEOP_REALTIME", "0")
    assert request_realtime() is False


def test_realtime_applies_to_the_loop_thread_only():
    import os

    result = {}

    def worker():
        loop = RateLoop(1000, realtime=True)
        loop.sleep()
        result["rt"] = loop.realtime
        result["policy"] = os.sched_getscheduler(0)

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the test's own thread is untouched
    if result["rt"]:
        assert result["policy"] == os.SCHED_FIFO


def test_realtime_io_is_inherited_by_new_threads_and_not_taken_by_a_niced_process():
    import os
    import subprocess
    import sys

    probe = (
        "import os, threading; from common.rate import request_realtime_io\n"
        "ok = request_realtime_io(); seen = []\n"
        "t = threading.Thread(target=lambda: "
        "seen.append(os.sched_getscheduler(0))); t.start(); t.join()\n"
        "print(int(ok), os.sched_getscheduler(0), seen[0])"
    )

    def run(nice: int) -> list[int]:
        out = subprocess.run(
            [sys.executable, "-c", probe],
            capture_output=True,
            text=True,
            check=True,
            preexec_fn=lambda: os.nice(nice),
            cwd=REPO,
        )
        return [int(v) for v in out.stdout.split()]

    assert run(5) == [0, os.SCHED_OTHER, os.SCHED_OTHER]  # a niced process yields
    if os.nice(0) == 0:  # only an un-niced runner can start an un-niced process
        ok, policy, thread_policy = run(0)
        if ok:  # permitted here (root or CAP_SYS_NICE)
            assert policy == thread_policy == os.SCHED_FIFO


def test_a_phased_loop_keeps_its_deadlines_on_the_clocks_grid_also_after_a_stall():
    import time

    period = 1_000_000
    loop = RateLoop(1000, phase_s=0.0004)
    for _ in range(5):
        assert loop.next_deadline_ns % period == 400_000
        loop.sleep()
    time.sleep(0.03)  # a stall of 30 periods: the schedule restarts from now, on the grid
    loop.sleep()
    assert loop.next_deadline_ns % period == 400_000
    assert loop.next_deadline_ns > time.perf_counter_ns()  # no burst of late ticks to catch up


def test_two_phased_loops_keep_their_offset_and_an_unphased_one_starts_a_period_from_now():
    import time

    consumer, producer = RateLoop(1000, phase_s=0.0008), RateLoop(1000, phase_s=0.0)
    assert (consumer.next_deadline_ns - producer.next_deadline_ns) % 1_000_000 == 800_000
    before = time.perf_counter_ns()
    free = RateLoop(1000)
    assert before + 1_000_000 <= free.next_deadline_ns <= time.perf_counter_ns() + 1_000_000


def test_normal_priority_runs_a_block_under_sched_other_and_restores_the_threads_policy():
    import os
    import subprocess
    import sys

    probe = (
        "import os; from common.rate import normal_priority, request_realtime_io\n"
        "ok = request_realtime_io()\n"
        "with normal_priority():\n"
        "    inside = os.sched_getscheduler(0)\n"
        "print(int(ok), inside, os.sched_getscheduler(0))"
    )
    if os.nice(0) != 0:
        return  # a niced runner cannot start a process that may take SCHED_FIFO
    out = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
    )
    ok, inside, after = (int(v) for v in out.stdout.split())
    assert inside == os.SCHED_OTHER
    assert after == (os.SCHED_FIFO if ok else os.SCHED_OTHER)
