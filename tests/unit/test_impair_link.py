"""The impaired send path: loss/dup statistics, bursts, delay and order, reordering, determinism."""

from __future__ import annotations

import threading
import time

from common.impair import REORDER_MAX_HOLD_MS, ImpairedLink, Impairment

KEY = "teleop/t/imu/upper"


class FakeClock:
    """Advances only when told: bursts in exact milliseconds, no scheduler needed without delay."""

    def __init__(self):
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


def _run(spec: Impairment, n: int, step_ms: float = 1.0) -> tuple[list[int], ImpairedLink]:
    """Send payloads 0..n-1, one per ``step_ms`` of fake time; return what came out, in order."""
    clock, out = FakeClock(), []
    link = ImpairedLink(spec, clock_ns=clock)
    send = link.wrap(KEY, lambda p: out.append(int(p)))
    for i in range(n):
        send(str(i).encode())
        clock.now_ns += int(step_ms * 1e6)
    return out, link


def test_loss_rate_matches_the_spec():
    n, p = 20_000, 0.1
    out, link = _run(Impairment(loss=p), n)
    lost = n - len(out)
    # Binomial(n, p): sd = 42 puts; 5 sd either side.
    assert abs(lost - n * p) < 5 * (n * p * (1 - p)) ** 0.5
    assert link.counters()[f"impair_lost:{KEY}"] == lost
    assert out == sorted(out) and len(set(out)) == len(
        out
    )  # loss alone neither reorders nor duplicates


def test_duplication_rate_matches_the_spec():
    n, p = 20_000, 0.2
    out, link = _run(Impairment(dup=p), n)
    extra = len(out) - n
    assert abs(extra - n * p) < 5 * (n * p * (1 - p)) ** 0.5
    assert link.counters()[f"impair_duplicated:{KEY}"] == extra
    assert sorted(set(out)) == list(range(n))  # every put arrives, some twice, in order
    assert out == sorted(out)


def test_bursts_drop_every_put_for_their_length():
    n, burst_ms = 20_000, 20
    out, link = _run(Impairment(loss=0.01, burst_ms=burst_ms), n, step_ms=1.0)
    received = set(out)
    runs, run = [], 0
    for i in range(n):
        if i in received:
            if run:
                runs.append(run)
            run = 0
        else:
            run += 1
    assert len(runs) > 50
    # One put per ms: a loss event takes exactly 20 puts; back-to-back events make multiples of 20.
    assert all(r % burst_ms == 0 for r in runs), sorted(set(runs))
    assert sum(runs) == link.counters()[f"impair_lost:{KEY}"]


def test_same_seed_same_fate_other_seed_other_fate():
    spec = Impairment(loss=0.2, dup=0.1)
    assert _run(spec, 2000)[0] == _run(spec, 2000)[0]
    assert _run(spec, 2000)[0] != _run(Impairment(loss=0.2, dup=0.1, seed=1), 2000)[0]


def test_each_key_has_its_own_stream():
    clock, out = FakeClock(), {"a": [], "b": []}
    link = ImpairedLink(Impairment(loss=0.5), clock_ns=clock)
    sends = {k: link.wrap(f"teleop/t/imu/{k}", lambda p, k=k: out[k].append(int(p))) for k in out}
    for i in range(500):
        sends["a"](str(i).encode())
        sends["b"](str(i).encode())
    assert out["a"] != out["b"]
    # Interleaving other keys does not change a key's fate.
    solo = ImpairedLink(Impairment(loss=0.5), clock_ns=FakeClock())
    got = []
    send = solo.wrap("teleop/t/imu/a", lambda p: got.append(int(p)))
    for i in range(500):
        send(str(i).encode())
    assert got == out["a"]


def _collect(spec: Impairment, n: int, gap_s: float = 0.0):
    """Real clock and scheduler: returns [(payload index, put time, arrival time)]."""
    arrivals, put_times, done = [], {}, threading.Event()
    link = ImpairedLink(spec)

    def sink(p: bytes) -> None:
        arrivals.append((int(p), time.monotonic_ns()))
        if len(arrivals) >= n:
            done.set()

    send = link.wrap(KEY, sink)
    for i in range(n):
        put_times[i] = time.monotonic_ns()
        send(str(i).encode())
        if gap_s:
            time.sleep(gap_s)
    assert done.wait(10.0), f"only {len(arrivals)} of {n} arrived"
    link.close()
    return [(i, put_times[i], t) for i, t in arrivals], link


def test_delay_and_jitter_hold_each_put_at_least_the_delay_and_keep_order():
    delay_ms = 30
    got, _ = _collect(Impairment(delay_ms=delay_ms, jitter_ms=20), 60, gap_s=0.001)
    assert [i for i, _, _ in got] == list(range(60))
    assert all(arrived - put >= delay_ms * 1e6 for _, put, arrived in got)


def test_reordering_swaps_a_put_with_the_next_one():
    n, out, last = 400, [], threading.Event()
    link = ImpairedLink(Impairment(reorder=0.2))  # real clock: a held last put is released by time

    def sink(p: bytes) -> None:
        out.append(int(p))
        if len(out) == n:
            last.set()

    send = link.wrap(KEY, sink)
    for i in range(n):
        send(str(i).encode())
    assert last.wait(5 + REORDER_MAX_HOLD_MS / 1e3)
    link.close()
    assert sorted(out) == list(range(n))  # nothing lost, nothing duplicated
    swaps = [(out[i], out[i + 1]) for i in range(n - 1) if out[i] > out[i + 1]]
    assert len(swaps) > 20 and all(a == b + 1 for a, b in swaps)  # only neighbours trade places
    # Every held put shows as a swap, except a held last put (released by time, in its place).
    assert link.counters()[f"impair_reordered:{KEY}"] - len(swaps) in (0, 1)
