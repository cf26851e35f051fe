"""teleop bench latency: when the host has a complete band pair (pure bookkeeping, no stack)."""

from teleop.bench.latency import PAIR_WAIT_NS, pair_ready_ns

MS = 1_000_000


def test_pair_ready_waits_for_the_upper_arm_sample_at_or_after_the_forearm_one():
    forearm = {100 * MS: 110 * MS}  # source time -> publish time
    upper = {95 * MS: 104 * MS, 105 * MS: 125 * MS}  # the bracketing upper sample comes late
    assert pair_ready_ns(forearm, upper) == {100 * MS: 125 * MS}


def test_pair_ready_is_the_forearm_publish_when_the_upper_arm_was_there_first():
    forearm = {100 * MS: 130 * MS}
    upper = {100 * MS: 112 * MS}
    assert pair_ready_ns(forearm, upper) == {100 * MS: 130 * MS}


def test_pair_ready_stops_waiting_when_the_forearm_runs_a_pair_wait_ahead():
    forearm = {100 * MS: 110 * MS, 100 * MS + PAIR_WAIT_NS: 131 * MS}
    upper = {90 * MS: 95 * MS}  # the upper arm never catches up
    assert pair_ready_ns(forearm, upper) == {100 * MS: 131 * MS}  # the newer forearm sample is never ready
