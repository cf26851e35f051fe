"""teleop bench latency over a real router: the probe pairs each hop's messages; the reference
loop, a process beside the stack, reports each second."""

from teleop.bench.loop_reports import (
    ReferenceLoop,
)
from tests.waiting import wait_for


def test_the_reference_loop_reports_each_second_and_is_summarised_over_the_span_asked():
    import os

    import psutil

    cpu = max(os.sched_getaffinity(0))
    with ReferenceLoop(max_duration_s=2.5, cpu=cpu) as reference:
        process = psutil.Process(reference._proc.pid)
        wait_for(
            lambda: process.cpu_affinity() == [cpu], 30, "the reference loop pinned to its CPU"
        )
        reference._proc.wait(
            timeout=60
        )  # it ends by itself after 2.5 s: two whole seconds reported
    everything = reference.summary(None)
    assert everything["ticks"] == 1000 and everything["rate_hz"] > 0  # the second after the first
    assert reference.summary((0, 1)) == {}  # no second ended in that span


def _probe_and_publishers(zsession, session: str, *key_names: str):
    """A LatencyProbe of ``session`` over a real router,
    and a publisher on each of its keys named."""
    import time

    from common.bus import Bus
    from schemas.keys import SessionKeys
    from teleop.bench.latency_probe import LatencyProbe

    keys = SessionKeys(session)
    bus = Bus(zsession, "bench")
    probe = LatencyProbe(bus, keys)
    publishers = [bus.publisher(getattr(keys, name), block=True) for name in key_names]
    time.sleep(0.5)  # the subscriptions reach the router
    return keys, probe, publishers


def _hop_ms(probe, hop: str, count: int) -> list[float]:
    """The probe's ``hop`` [ms], sorted, once it has ``count`` of them (or after 5 s)."""
    import time

    deadline = time.monotonic() + 5.0
    while len(probe.hops_ns()[hop]) < count and time.monotonic() < deadline:
        time.sleep(0.05)
    return sorted(probe.hops_ns()[hop] / 1e6)


def test_emg_to_robot_pairs_each_real_flip_with_the_first_target_carrying_it(zsession):
    """Over a real router: the first decision
    (relaxed, as the targets were all along) is no flip."""
    import time

    from schemas.messages import GripState, RobotTarget

    keys, probe, (grips, targets) = _probe_and_publishers(
        zsession, "grip_probe", "grip", "robot_target"
    )

    def target(seq: int, closed: bool) -> None:
        targets.put(
            RobotTarget(
                session=keys.session,
                seq=seq,
                source_ts_ns=1,
                position_m=(0.3, 0.0, 0.5),
                quaternion=(0.0, 1.0, 0.0, 0.0),
                gripper_closed=closed,
                engaged=True,
            )
        )

    target(0, False)  # the targets carry "open" from the start
    time.sleep(0.05)
    for seq, (closed, target_lag_s) in enumerate(((False, None), (True, 0.02), (False, 0.03))):
        grips.put(
            GripState(
                session=keys.session,
                seq=seq,
                source_ts_ns=1,
                probability=0.9 if closed else 0.1,
                closed=closed,
            )
        )
        if target_lag_s is not None:
            time.sleep(target_lag_s)
            target(seq + 1, closed)
        time.sleep(0.2)
    lags_ms = _hop_ms(probe, "emg_to_robot", 2)
    assert len(lags_ms) == 2  # the close and the open; not the first "open", which changed nothing
    assert 15 < lags_ms[0] < 1000 and 25 < lags_ms[1] < 1000, (
        lags_ms
    )  # publish times: at least the sleeps


def test_ingest_to_emg_pairs_a_frame_with_the_decision_at_its_newest_sample(zsession):
    import time

    from schemas.messages import EmgFrame, GripState

    keys, probe, (frames, grips) = _probe_and_publishers(zsession, "emg_probe", "emg_raw", "grip")
    for seq, newest_ns in enumerate(
        (1_000_000, 11_000_000)
    ):  # the second ends mid-hop: no decision at it
        frames.put(
            EmgFrame(
                session=keys.session, seq=seq, source_ts_ns=newest_ns, samples=[[0] * 8, [1] * 8]
            )
        )
    time.sleep(0.03)
    grips.put(
        GripState(
            session=keys.session, seq=0, source_ts_ns=1_000_000, probability=0.1, closed=False
        )
    )
    lags_ms = _hop_ms(probe, "ingest_to_emg", 1)
    assert len(lags_ms) == 1 and 25 < lags_ms[0] < 1000, (
        lags_ms
    )  # publish to publish: at least the sleep
