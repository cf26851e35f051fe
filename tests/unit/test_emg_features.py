"""Window features (paper eq. 5-8) against values computed by hand."""

import numpy as np
import pytest

from services.emg.features import FeatureConfig, window_count, window_ends, window_features

# 6 samples x 2 channels; window 4, hop 2 -> windows over rows 0-3 and 2-5.
X = np.array([[1, -2], [3, 0], [-1, 4], [2, -2], [0, 1], [1, 1]], dtype=np.int16)
CFG = FeatureConfig(window=4, hop=2, channels=2)


def test_features_match_hand_computed_values():
    # Window 0, ch1 = [1, 3, -1, 2]: MAV 7/4; WL |2|+|-4|+|3| = 9; RMS sqrt(15/4).
    #           ch2 = [-2, 0, 4, -2]: MAV 8/4; WL 2+4+6 = 12; RMS sqrt(24/4).
    # Window 1, ch1 = [-1, 2, 0, 1]: MAV 1; WL 3+2+1 = 6; RMS sqrt(6/4).
    #           ch2 = [4, -2, 1, 1]: MAV 2; WL 6+3+0 = 9; RMS sqrt(22/4).
    expected = np.array(
        [
            [1.75, 9, np.sqrt(15 / 4), 2.0, 12, np.sqrt(6.0)],
            [1.0, 6, np.sqrt(1.5), 2.0, 9, np.sqrt(5.5)],
        ]
    )
    np.testing.assert_allclose(window_features(X, CFG), expected, rtol=1e-12)
    assert CFG.names() == ["mav_ch1", "wl_ch1", "rms_ch1", "mav_ch2", "wl_ch2", "rms_ch2"]


def test_windows_end_where_decisions_are_due():
    assert window_count(6, CFG) == 2 and window_count(3, CFG) == 0
    np.testing.assert_array_equal(window_ends(6, CFG), [3, 5])
    assert window_features(X[:3], CFG).shape == (0, 6)


def test_feature_subset_and_log_option():
    wl_only = FeatureConfig(window=4, hop=2, channels=2, features=("wl",))
    np.testing.assert_array_equal(window_features(X, wl_only), [[9, 12], [6, 9]])
    logged = FeatureConfig(window=4, hop=2, channels=2, log=True)
    np.testing.assert_allclose(window_features(X, logged), np.log1p(window_features(X, CFG)))
    assert logged.names()[0] == "log1p_mav_ch1"


def test_float_input_equals_integer_input():
    rng = np.random.default_rng(0)
    x = rng.integers(-128, 128, size=(500, 8)).astype(np.int16)
    cfg = FeatureConfig()
    np.testing.assert_allclose(
        window_features(x.astype(np.float64), cfg), window_features(x, cfg), rtol=1e-12
    )


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        window_features(np.zeros((10, 3)), CFG)
    with pytest.raises(ValueError, match="subset"):
        FeatureConfig(features=("mav", "zc"))
    with pytest.raises(ValueError, match="hop"):
        FeatureConfig(hop=0)
    assert FeatureConfig.from_dict(CFG.to_dict()) == CFG
