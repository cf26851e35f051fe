"""sEMG window features (paper eq. 5-8), vectorised over sliding windows.

A window is ``window`` consecutive samples (N_t); windows start every ``hop`` samples, so window
k covers samples [k*hop, k*hop + window) and its decision is due at its last sample. Per channel i
(raw counts x_ij, j = 1..N_t):

- ``mav``: F_MAV = 1/N_t * sum_j |x_ij|                      (eq. 5)
- ``wl``:  F_WL  = sum_{j=1}^{N_t-1} |x_i(j+1) - x_ij|        (eq. 6)
- ``rms``: F_RMS = sqrt(1/N_t * sum_j x_ij^2)                 (eq. 7)

The feature vector is ordered as eq. (8): [MAV_1, WL_1, RMS_1, ..., MAV_8, WL_8, RMS_8].
``log=True`` (an option, not the paper) feeds log(1 + F) instead: sEMG amplitude varies by a gain
between wearings and people, which is an additive offset in log space.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

PAPER_FEATURES = ("mav", "wl", "rms")
KNOWN_FEATURES = PAPER_FEATURES


@dataclass(frozen=True)
class FeatureConfig:
    """How windows are cut and which features describe them. Defaults: the paper's."""

    window: int = 100  # N_t [samples]
    hop: int = 10  # samples between decisions
    features: tuple[str, ...] = PAPER_FEATURES
    log: bool = False
    channels: int = 8

    def __post_init__(self) -> None:
        if self.window < 2:
            raise ValueError(f"window must be >= 2 samples, got {self.window}")
        if self.hop < 1:
            raise ValueError(f"hop must be >= 1 sample, got {self.hop}")
        unknown = set(self.features) - set(KNOWN_FEATURES)
        if unknown or not self.features:
            raise ValueError(
                f"features must be a non-empty subset of {KNOWN_FEATURES}, got {self.features}"
            )
        object.__setattr__(self, "features", tuple(self.features))

    def names(self) -> list[str]:
        """Feature names in vector order (eq. 8): channel-major, features in the given order."""
        prefix = "log1p_" if self.log else ""
        return [f"{prefix}{f}_ch{c + 1}" for c in range(self.channels) for f in self.features]

    def to_dict(self) -> dict:
        return asdict(self) | {"features": list(self.features)}

    @classmethod
    def from_dict(cls, d: dict) -> FeatureConfig:
        return cls(**(d | {"features": tuple(d["features"])}))


def window_count(n_samples: int, config: FeatureConfig) -> int:
    """How many full windows fit in ``n_samples``."""
    return 0 if n_samples < config.window else (n_samples - config.window) // config.hop + 1


def window_ends(n_samples: int, config: FeatureConfig) -> np.ndarray:
    """Index of the last sample of every window (where its decision is due)."""
    return np.arange(window_count(n_samples, config)) * config.hop + config.window - 1


def _window_sums(values: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    """Sum of ``values`` over [start, start + length) for every start, via one cumulative sum."""
    csum = np.zeros((len(values) + 1, values.shape[1]), dtype=values.dtype)
    np.cumsum(values, axis=0, out=csum[1:])
    return csum[starts + length] - csum[starts]


def window_features(emg: np.ndarray, config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """Features of every window of ``emg`` (n_samples, channels) -> (n_windows, n_features).

    Integer input is summed exactly in int64; the result is float64.
    """
    emg = np.asarray(emg)
    if emg.ndim != 2 or emg.shape[1] != config.channels:
        raise ValueError(f"emg must be (n, {config.channels}), got {emg.shape}")
    x = emg.astype(np.int64) if np.issubdtype(emg.dtype, np.integer) else emg.astype(np.float64)
    n_windows = window_count(len(x), config)
    starts = np.arange(n_windows) * config.hop
    n_t = config.window
    per_feature = {}
    if "mav" in config.features:
        per_feature["mav"] = _window_sums(np.abs(x), starts, n_t) / n_t
    if "rms" in config.features:
        per_feature["rms"] = np.sqrt(_window_sums(x * x, starts, n_t) / n_t)
    if "wl" in config.features:
        # |x_(j+1) - x_j| for j inside the window: the window's N_t - 1 differences.
        diffs = np.abs(np.diff(x, axis=0)) if len(x) > 1 else np.zeros((0, x.shape[1]), x.dtype)
        per_feature["wl"] = _window_sums(diffs, starts, n_t - 1).astype(np.float64)
    # (n_windows, channels, features) -> channel-major rows as in eq. (8).
    out = np.stack([per_feature[f] for f in config.features], axis=2).reshape(
        n_windows, len(config.features) * config.channels
    )
    return np.log1p(out) if config.log else out
