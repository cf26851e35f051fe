"""Which windows of a labelled recording carry a label (for training, and for the tools' scoring).

A window is labelled when all its samples carry one label and it starts at least ``settle`` samples
after the last label change (labels switch on a prompt; the person reacts later). Training may
also leave out windows that end less than ``lead`` before the next change (some people anticipate
the prompt). Otherwise a window is UNSCORED: neither trained on nor scored.
"""

from __future__ import annotations

import numpy as np

from common.myo_readings import Segment, samples_since_change
from services.emg.features import FeatureConfig, window_count

#: Training skips this long after each prompt change [s].
SETTLE_S = 0.5
UNSCORED, REST, FIST = -1, 0, 1


def window_labels(
    grip: np.ndarray,
    since_change: np.ndarray,
    config: FeatureConfig,
    settle: int,
    usable: np.ndarray | None = None,
) -> np.ndarray:
    """Per window: FIST, REST or UNSCORED, from per-sample labels ``grip`` (True = fist), samples
    since the last change of those labels, ``settle`` [samples] and optionally a per-sample
    ``usable`` mask (a window with an unusable sample is UNSCORED)."""
    n_windows = window_count(len(grip), config)
    starts = np.arange(n_windows) * config.hop
    ends = starts + config.window - 1
    # One label throughout <=> no change inside (start, end] <=> since_change[end] >= end - start.
    keep = (since_change[ends] >= config.window - 1) & (since_change[starts] >= settle)
    if usable is not None:
        bad = np.r_[0, np.cumsum(~np.asarray(usable, dtype=bool))]
        keep &= bad[ends + 1] == bad[starts]
    targets = np.where(np.asarray(grip)[ends], FIST, REST).astype(np.int8)
    targets[~keep] = UNSCORED
    return targets


def samples_until_change(grip: np.ndarray) -> np.ndarray:
    """For each sample, how many samples until the label next changes (large after the last)."""
    return samples_since_change(np.asarray(grip)[::-1])[::-1]


def window_targets(
    segment: Segment, config: FeatureConfig, settle_s: float = SETTLE_S, lead_s: float = 0.0
) -> np.ndarray:
    """Per window of ``segment``, by its own (prompt) labels: FIST, REST or UNSCORED; a window
    ending less than ``lead_s`` before the next label change is UNSCORED too."""
    rate = segment.sample_rate_hz
    targets = window_labels(segment.grip, segment.since_change, config, int(round(settle_s * rate)))
    lead = int(round(lead_s * rate))
    if lead > 0 and len(targets):
        ends = np.arange(len(targets)) * config.hop + config.window - 1
        targets[samples_until_change(segment.grip)[ends] < lead] = UNSCORED
    return targets
