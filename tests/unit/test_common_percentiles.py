"""Log-spaced timing histograms: percentiles read from them, added up over reports,
sent as messages."""

import numpy as np

from common.percentiles import (
    PercentileWindow,
    histogram_percentile,
    log_histogram,
    merge_histograms,
)
from schemas.messages import HISTOGRAM_BIN_RATIO, HISTOGRAM_BINS, ServiceStats, TimingHistogram


def test_a_percentile_from_the_bins_is_at_most_one_bin_above_the_values_own():
    rng = np.random.default_rng(0)
    values = rng.lognormal(mean=3.0, sigma=0.6, size=5000)  # µs, ~20 µs with a long tail
    counts = log_histogram(values).counts
    assert sum(counts.values()) == values.size
    for q in (1, 50, 90, 99, 99.9, 100):
        exact = np.percentile(values, q, method="inverted_cdf")
        assert exact <= histogram_percentile(counts, q) <= exact * HISTOGRAM_BIN_RATIO


def test_histograms_of_parts_add_up_to_the_histogram_of_the_whole():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(5, 80, 700), rng.uniform(40, 900, 300)
    assert (
        merge_histograms([log_histogram(a), log_histogram(b)])
        == log_histogram(np.concatenate([a, b])).counts
    )
    assert np.isnan(histogram_percentile(merge_histograms([]), 99))


def test_values_off_the_bins_land_in_the_end_bins():
    counts = log_histogram(np.array([0.0, -3.0, 1e-9, 1e12, np.inf, np.nan])).counts
    assert counts == {HISTOGRAM_BINS[0]: 3, HISTOGRAM_BINS[1]: 3}


def test_a_window_reports_its_values_once_and_its_histogram_survives_the_wire():
    window = PercentileWindow()
    for v in (10.0, 20.0, 30.0):
        window.add(v)
    summary, histogram = window.take()
    assert summary["n"] == 3 and summary["max"] == 30.0 and sum(histogram.counts.values()) == 3
    assert window.take() == ({}, None)
    stats = ServiceStats(
        session="s",
        seq=0,
        source_ts_ns=1,
        service="robot",
        timings_us={"ik": summary},
        histograms_us={"ik": histogram},
    )
    again = ServiceStats.model_validate_json(
        stats.model_dump_json()
    )  # JSON keys are strings: back to bins
    assert again.histograms_us["ik"] == histogram
    assert isinstance(next(iter(again.histograms_us["ik"].counts)), int)


def test_a_histogram_refuses_bins_it_does_not_have():
    import pydantic
    import pytest

    with pytest.raises(pydantic.ValidationError):
        TimingHistogram(counts={HISTOGRAM_BINS[1] + 1: 1})
    with pytest.raises(pydantic.ValidationError):
        TimingHistogram(counts={0: -1})
