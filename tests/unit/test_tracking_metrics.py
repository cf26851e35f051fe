"""Tracking metrics (paper eq. 18-19) and the alignment of T_H and T_R,
against hand-worked values."""

import numpy as np
import pytest

from teleop.tracking import align, mae, rmse

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def test_rmse_and_mae_per_axis_by_hand():
    # errors per axis: x (3, -4), y (1, 1), z (0, 2)
    error = np.array([[3.0, 1.0, 0.0], [-4.0, 1.0, 2.0]])
    # x: sqrt((9 + 16) / 2) = sqrt(12.5), mean |.| = 3.5; y: 1, 1; z: sqrt(2), 1
    np.testing.assert_allclose(rmse(error), [np.sqrt(12.5), 1.0, np.sqrt(2.0)], rtol=1e-15)
    np.testing.assert_allclose(mae(error), [3.5, 1.0, 1.0], rtol=1e-15)


def test_align_references_both_paths_at_the_engage_and_scores_at_robot_instants():
    # Truth every 10 ms: the wrist moves along y at 1 m/s from its engage value 0.2.
    truth_t = T0 + np.arange(0, 101) * 10 * MS
    truth_p = np.column_stack([np.full(101, 0.5), 0.2 + (truth_t - T0) / 1e9, np.zeros(101)])
    # Robot samples every 20 ms, the first two before the engage; engaged from sample 2 (t = 40 ms).
    robot_t = T0 + np.arange(0, 40) * 20 * MS + 5 * MS  # not on the truth grid: interpolated
    engaged = np.arange(40) >= 2
    # The TCP starts at 0.3 (any start: only displacements count) and follows 10 ms late,
    # at scale 2.
    t_s = (robot_t - T0) / 1e9
    robot_p = np.column_stack(
        [np.full(40, 0.4), 0.3 + 2 * np.maximum(t_s - 0.045 - 0.010, 0.0), np.zeros(40)]
    )
    result = align(truth_t, truth_p, robot_t, robot_p, engaged, scale=2.0)
    assert result.t_s[0] == 0.0 and len(result.t_s) == 38
    np.testing.assert_allclose(result.t_s, (robot_t[2:] - robot_t[2]) / 1e9)
    # T_H = 2 (t − 45 ms) along y; T_R = 2 max(t − 55 ms, 0): the lag costs 2 · 10 ms · 1 m/s =
    # 20 mm. (Interpolating at epoch nanoseconds in float64 resolves 256 ns: 0.5 µm at 2 m/s.)
    np.testing.assert_allclose(result.human_m[:, 1], 2 * result.t_s, atol=1e-6)
    error = result.error_m
    np.testing.assert_allclose(error[0], 0.0, atol=1e-6)
    np.testing.assert_allclose(error[1:, 1], 0.02, atol=1e-6)  # 20 ms later on: the lag
    np.testing.assert_allclose(error[:, [0, 2]], 0.0, atol=1e-12)
    m = result.metrics()
    n = len(error)
    assert m["y"]["mae_m"] == pytest.approx(0.02 * (n - 1) / n, rel=1e-4)
    assert m["y"]["rmse_m"] == pytest.approx(np.sqrt(0.02**2 * (n - 1) / n), rel=1e-4)
    assert m["x"] == {"rmse_m": 0.0, "mae_m": 0.0}


def test_align_counts_every_sample_after_the_engage_and_reports_time_not_following():
    truth_t = T0 + np.arange(0, 11) * 10 * MS  # 0..100 ms
    truth_p = np.zeros((11, 3))
    robot_t = T0 + np.array([0, 20, 40, 60, 80, 120]) * MS  # the last is after the truth ends
    engaged = np.array(
        [False, True, True, False, True, True]
    )  # a disengaged gap at 60 ms still counts
    following = engaged.copy()
    robot_p = np.zeros((6, 3))
    result = align(truth_t, truth_p, robot_t, robot_p, engaged, following=following)
    np.testing.assert_allclose(result.t_s, [0.0, 0.02, 0.04, 0.06])
    assert result.not_following_s == pytest.approx(0.02)  # the 60 ms sample, until the next one
    with pytest.raises(ValueError, match="never engaged"):
        align(truth_t, truth_p, robot_t, robot_p, np.zeros(6, dtype=bool))


def test_align_scores_the_drawn_path_plus_the_measured_delay_and_the_orientation():
    # The wrist moves along y (a smooth bump) from 1 s to 3 s; the robot follows 50 ms late.
    t = np.arange(0, 4000, 10) * MS

    def bump(ts):
        return 0.1 * np.sin(np.pi * np.clip((ts / 1e9 - 1.0) / 2.0, 0, 1)) ** 2

    truth_p = np.column_stack([np.zeros(len(t)), bump(t), np.zeros(len(t))])
    angle = np.radians(20) * bump(t) / 0.1  # the hand turns about z with the bump
    truth_q = np.column_stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)])
    lag = 50 * MS
    robot_p = np.column_stack([np.zeros(len(t)), bump(t - lag), np.zeros(len(t))])
    robot_q = np.column_stack(
        [np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)]
    )  # no lag
    result = align(
        T0 + t,
        truth_p,
        T0 + t,
        robot_p,
        np.ones(len(t), dtype=bool),
        truth_q=truth_q,
        robot_q=robot_q,
        window_ns=(T0 + 1000 * MS, T0 + 3000 * MS),
    )
    assert result.motion_delay_s == pytest.approx(0.05, abs=0.002)
    assert result.t_s[0] == pytest.approx(1.0) and result.t_s[-1] == pytest.approx(3.05, abs=0.011)
    assert result.metrics()["orientation_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
    turned = np.column_stack(
        [np.ones(len(t)), 0 * angle, 0 * angle, 0 * angle]
    )  # the TCP never turns
    held = align(
        T0 + t,
        truth_p,
        T0 + t,
        robot_p,
        np.ones(len(t), dtype=bool),
        truth_q=truth_q,
        robot_q=turned,
    )
    assert np.max(held.orientation_error_deg) == pytest.approx(20.0, abs=0.01)
