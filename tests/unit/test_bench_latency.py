"""teleop bench latency's bookkeeping: when the host has a complete band pair, how loop reports
are summarised and judged, the tables and the picture (no processes, no router)."""

import numpy as np

from common.percentiles import PercentileWindow, log_histogram
from schemas.messages import HISTOGRAM_BIN_RATIO, LoopStats
from teleop.bench.latency import goal_checks
from teleop.bench.latency_probe import PAIR_WAIT_NS, pair_ready_ns
from teleop.bench.loop_reports import (
    count_bad_seconds,
    summarise_loop,
    summarise_timing,
)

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
    assert pair_ready_ns(forearm, upper) == {
        100 * MS: 131 * MS
    }  # the newer forearm sample is never ready


def _loop_second(rate: float, jitter_us: list[float], overruns: int, ticks: int) -> LoopStats:
    return LoopStats(
        rate_hz=rate,
        period_p50_us=1000.0,
        jitter_p99_us=float(np.percentile(jitter_us, 99)),
        overruns=overruns,
        ticks=ticks,
        jitter_histogram_us=log_histogram(np.array(jitter_us)),
    )


def test_a_loop_run_is_summarised_from_its_per_second_reports():
    calm, bad = [10.0] * 990 + [30.0] * 10, [10.0] * 980 + [400.0] * 20
    reports = [
        _loop_second(999.0, calm, 1, 1000),
        _loop_second(1000.0, bad, 2, 2000),
        _loop_second(1001.0, calm, 0, 3000),
    ]
    summary = summarise_loop(reports)  # the first report is the baseline: two intervals after it
    # p99 of the 2000 periods after it: 30 of them above 10 µs (20 at 400, 10 at 30),
    # so the 1980th is 30 µs
    assert 30.0 <= summary.pop("jitter_p99_us") <= 30.0 * HISTOGRAM_BIN_RATIO
    assert summary == {
        "rate_hz": 1000.5,
        "jitter_p99_worst_second_us": 400.0,
        "overruns": 2,
        "ticks": 2000,
        "overrun_percent": 0.1,
    }
    assert summarise_loop(reports[:1]) == {} and summarise_loop([]) == {}


def test_a_span_of_reports_is_summarised_from_the_report_before_it():
    from teleop.bench.loop_reports import with_baseline

    reports = [
        (t, _loop_second(1000.0, [j] * 1000, o, 1000 * t))
        for t, j, o in ((1, 900.0, 9), (2, 30.0, 1), (3, 40.0, 0), (4, 800.0, 7))
    ]
    chosen = with_baseline(reports, lambda t: 2 <= t <= 3)
    assert [r.ticks for r in chosen] == [1000, 2000, 3000]  # baseline, then the span
    summary = summarise_loop(chosen)
    assert 40.0 <= summary.pop("jitter_p99_us") <= 40.0 * HISTOGRAM_BIN_RATIO
    assert summary == {
        "rate_hz": 1000.0,
        "jitter_p99_worst_second_us": 40.0,
        "overruns": 1,
        "ticks": 2000,
        "overrun_percent": 0.05,
    }
    assert with_baseline(reports, lambda t: t > 9) == []


def test_a_bad_second_is_the_hosts_when_a_bare_loop_had_one_overlapping_it():
    s = int(1e9)
    ours = [
        (t * s, _loop_second(1000.0, [j] * 1000, o, 1000 * t))
        for t, j, o in ((1, 20.0, 2), (2, 900.0, 3), (3, 600.0, 1))
    ]
    # the bare loops' seconds end 0.4 s later: CPU 0's bad one, (0.4, 1.4] s, overlaps our second
    # (1, 2] s
    cpu0 = [
        (t * s + 4 * s // 10, _loop_second(1000.0, [j] * 1000, o, 1000 * t))
        for t, j, o in ((1, 700.0, 1), (2, 10.0, 0))
    ]
    cpu1 = [
        (t * s + 4 * s // 10, _loop_second(1000.0, [10.0] * 1000, 0, 1000 * t)) for t in (1, 2, 3)
    ]
    # CPU 0's overrun in (0.4, 1.4] s overlaps our seconds (0, 1] and (1, 2]: 2 + 3 of our overruns
    assert count_bad_seconds(ours, [cpu0, cpu1], 250.0) == {
        "bad_seconds": 2,
        "bad_seconds_host": 1,
        "overruns_host": 5,
    }
    assert count_bad_seconds(ours, [cpu1], 250.0) == {
        "bad_seconds": 2,
        "bad_seconds_host": 0,
        "overruns_host": 0,
    }
    assert count_bad_seconds(ours, [], 1000.0) == {
        "bad_seconds": 0,
        "bad_seconds_host": 0,
        "overruns_host": 0,
    }


def _report(**changes) -> dict:
    loop = {"rate_hz": 999.5, "jitter_p99_us": 80.0, "overrun_percent": 0.002}
    report = {
        "e2e_ms": {"p99": 3.4},
        "loops": {"sync": dict(loop), "robot": dict(loop)},
        "ik_us": {"p99": 55.0},
        "cpu_percent_per_session": 74.0,
    }
    for path, value in changes.items():
        *keys, last = path.split("__")
        target = report
        for key in keys:
            target = target[key]
        target[last] = value
    return report


def test_goal_checks_meet_every_goal_within_its_limit():
    checks = {c["goal"]: c for c in goal_checks(_report())}
    assert all(c["met"] for c in checks.values())
    assert checks["loop jitter p99"]["measured"] == [80.0, 80.0]
    assert (
        abs(checks["loop rate off 1 kHz"]["measured"][0] - 0.05) < 1e-12
    )  # 999.5 Hz is 0.05 % off


def test_goal_checks_miss_a_goal_one_loop_misses_or_a_figure_that_is_missing_or_nan():
    def met(report):
        return {c["goal"]: c["met"] for c in goal_checks(report)}

    assert met(_report(loops__robot__jitter_p99_us=251.0))["loop jitter p99"] is False
    assert met(_report(loops__sync__rate_hz=1011.0))["loop rate off 1 kHz"] is False
    assert met(_report(loops__robot__overrun_percent=0.011))["loop overruns"] is False
    assert met(_report(e2e_ms__p99=float("nan")))["e2e p99"] is False
    missing = _report()
    del missing["loops"]["robot"]
    missing["ik_us"] = {}
    result = met(missing)
    assert (
        result["loop jitter p99"] is False
        and result["IK p99"] is False
        and result["e2e p99"] is True
    )


def test_a_timing_is_judged_on_all_its_values_with_the_worst_and_median_second_beside_it():
    from schemas.messages import ServiceStats

    rng = np.random.default_rng(3)
    seconds = [
        rng.normal(20.0, 3.0, 1000),
        rng.normal(22.0, 3.0, 1000),
        rng.normal(21.0, 3.0, 1000),
        [],
    ]
    seconds[1][:30] = 95.0  # one bad second: 3 % of its ticks, 1 % of all
    reports = []
    for i, values in enumerate(seconds):
        window = PercentileWindow()
        for v in values:
            window.add(float(v))
        summary, histogram = window.take()
        reports.append(
            ServiceStats(
                session="t",
                seq=i,
                source_ts_ns=0,
                publish_ts_ns=i,
                service="robot",
                timings_us={"ik": summary} if summary else {},
                histograms_us={"ik": histogram} if histogram else {},
            )
        )
    timing = summarise_timing(reports, "ik")
    every = np.concatenate(seconds[:3])
    for q in (50, 99):
        exact = np.percentile(every, q, method="inverted_cdf")
        assert exact <= timing[f"p{q}"] <= exact * HISTOGRAM_BIN_RATIO
    assert timing["p99"] < 60.0 < timing["p99_worst_second"] == 95.0
    assert timing["p99_median_second"] == max(
        np.percentile(seconds[0], 99), np.percentile(seconds[2], 99)
    )
    assert summarise_timing(reports, "control_tick") == {}


def test_goal_checks_hold_every_session_to_the_goals():
    sessions = {"a": _report(), "b": _report(loops__sync__jitter_p99_us=932.0, e2e_ms__p99=6.2)}
    checks = {c["goal"]: c for c in goal_checks(sessions["a"], sessions)}
    assert (
        checks["loop jitter p99"]["measured"] == [80.0, 80.0, 932.0, 80.0]
        and not checks["loop jitter p99"]["met"]
    )
    assert checks["e2e p99"]["measured"][1] == 6.2 and not checks["e2e p99"]["met"]
    assert checks["IK p99"]["met"] and checks["CPU per session"]["measured"] == [74.0]


def test_the_latency_picture_is_a_png_of_the_distributions_and_the_loops_seconds(tmp_path):
    import numpy as np
    from PIL import Image

    from teleop.bench.plots import plot_latency

    rng = np.random.default_rng(0)
    hops = {
        "e2e": rng.gamma(4.0, 0.7, 2000),
        "sync_to_robot": rng.gamma(2.0, 0.5, 2000),
        "emg_to_robot": np.array([]),
    }  # a hop without samples is left out, not an error
    loops = {
        "sync": (np.arange(20.0), rng.uniform(50, 400, 20), np.zeros(20), np.arange(20) >= 4),
        "robot": (
            np.arange(20.0),
            rng.uniform(50, 400, 20),
            np.zeros(20),
            np.zeros(20, dtype=bool),
        ),
        "reference": (np.array([]), np.array([]), np.array([]), np.array([], dtype=bool)),
    }
    png = plot_latency(
        hops,
        loops,
        "test",
        tmp_path / "sub" / "latency.png",
        e2e_goal_ms=5.0,
        jitter_goal_us=250.0,
        judged_s=(3.0, 18.0),
    )
    with Image.open(png) as image:
        assert image.format == "PNG" and image.size == (1320, 495)  # 12 x 4.5 in at 110 dpi


def test_only_the_reports_of_seconds_while_the_operator_streamed_count():
    from schemas.messages import ServiceStats
    from teleop.bench.loop_reports import reports_within

    s = 1_000_000_000
    reports = [
        ServiceStats(session="t", seq=i, source_ts_ns=t, publish_ts_ns=t, service="robot")
        for i, t in enumerate((10 * s, 11 * s, 12 * s, 13 * s, 14 * s))
    ]
    # the operator streamed from 10.5 s to 13.5 s:
    # the seconds ending at 12 and 13 s lie wholly within
    assert [
        r.publish_ts_ns for r in reports_within(reports, (10 * s + s // 2, 13 * s + s // 2))
    ] == [12 * s, 13 * s]
    assert (
        reports_within(reports, None) == []
    )  # no operator samples: no figures, not the start-up's


def test_the_tables_show_every_figure_of_a_report(capsys, monkeypatch):
    from teleop.bench.latency import _print_tables

    monkeypatch.setenv("COLUMNS", "240")  # rich's width: no cell wraps

    def loop(jitter, overruns, **extra):
        return {
            "rate_hz": 1000.0,
            "jitter_p99_us": jitter,
            "jitter_p99_worst_second_us": 2 * jitter,
            "overruns": overruns,
            "ticks": 13000,
            "overrun_percent": 100 * overruns / 13000,
            **extra,
        }

    hop = {"p50": 1.0, "p99": 2.0, "max": 3.5}
    session = {
        "e2e_ms": {"p50": 2.1, "p99": 3.2, "max": 4.0},
        "e2e_from_forearm_ms": {"p50": 8.0, "p99": 30.0, "max": 40.0},
        "filter_delay_ms": 0.0,
        "hops_ms": {"kinematics": hop, "sync_to_robot": hop},
        "loops": {
            "sync": loop(30.0, 1, bad_seconds=1, bad_seconds_host=1, overruns_host=1),
            "robot": loop(20.0, 3, bad_seconds=0, bad_seconds_host=0, overruns_host=2),
            "reference_cpu0": loop(15.0, 1),
            "reference_cpu1": {},
        },
        "ik_us": {"p50": 20.0, "p99": 41.5, "p99_worst_second": 47.0, "p99_median_second": 40.0},
        "kinematics_sample_us": {"p50": 230.0, "p99": 810.0},
        "emg_decide_us": {"p50": 180.0, "p99": 520.0},
    }
    report = {
        **session,
        "cpu_percent": {"robot": 30.0, "router": 10.0},
        "cpu_percent_per_session": 30.0,
        "sessions": 1,
        "host": {
            "busy_percent": 99.9,
            "steal_percent": 0.1,
            "busy_percent_without_idle_poll": 45.0,
        },
    }
    report["goals"] = goal_checks(report)
    _print_tables(report, {"lat": session})
    out = " ".join(capsys.readouterr().out.split())  # the tables wrap at the terminal's width
    assert "p99 41.5 µs (of all ticks; the worst second's 47.0, the median second's 40.0)" in out
    assert "kinematics per IMU sample: p50 230 µs, p99 810 µs" in out
    assert "emg per decision: p50 180 µs, p99 520 µs" in out
    assert "sync_to_robot │ 1.00 │ 2.00 │ 3.50" in out
    assert (
        "bare, CPU 0" in out and "bare, CPU 1" not in out
    )  # a bare loop without reports is left out
    assert (
        "sync: 1 of 1 overruns, 1 of 1 bad seconds; robot: 2 of 3 overruns, 0 of 0 bad seconds"
        in out
    )
    assert "missed" in out  # the overrun goal: 3 of 13 000
