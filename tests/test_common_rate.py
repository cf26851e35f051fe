"""RateLoop: absolute deadlines, statistics, and the real-time request."""

import threading

from common.rate import RateLoop, request_realtime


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

    probe = ("import os, threading; from common.rate import request_realtime_io\n"
             "ok = request_realtime_io(); seen = []\n"
             "t = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0))); t.start(); t.join()\n"
             "print(int(ok), os.sched_getscheduler(0), seen[0])")

    def run(nice: int) -> list[int]:
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                             preexec_fn=lambda: os.nice(nice), cwd=os.path.dirname(os.path.dirname(__file__)))
        return [int(v) for v in out.stdout.split()]

    assert run(5) == [0, os.SCHED_OTHER, os.SCHED_OTHER]  # a niced process yields
    if os.nice(0) == 0:  # only an un-niced runner can start an un-niced process
        ok, policy, thread_policy = run(0)
        if ok:  # permitted here (root or CAP_SYS_NICE)
            assert policy == thread_policy == os.SCHED_FIFO
