"""Grasp recognition from forearm sEMG (paper Sec. II-B): features, model, decision, service.

The public API for the tools (``teleop emg``) is what ``__all__`` names; each name is imported from
its module on first use, so importing the package costs nothing (the model pulls in scikit-learn).
"""

from __future__ import annotations

import importlib

_WHERE = {
    "adaptation": ("ADAPT_L2", "adapt"),
    "calibration": ("StreamCalibrator", "label_by_schedule", "parse_plan", "prompt_schedule"),
    "configs": ("CONFIGS", "DetectorConfig", "detector_config"),
    "decision": ("DECISIONS", "make_decision", "run"),
    "features": ("FeatureConfig", "window_count", "window_ends", "window_features"),
    "laterality": ("for_arm", "model_arm"),
    "labels": (
        "FIST",
        "REST",
        "SETTLE_S",
        "UNSCORED",
        "samples_until_change",
        "window_labels",
        "window_targets",
    ),
    "model": ("GraspModel", "ModelError", "StreamSpec", "dumps", "load", "loads", "save", "train"),
    "stream": ("GraspStream", "sample_times_ns"),
}
_MODULE = {name: module for module, names in _WHERE.items() for name in names}
__all__ = sorted(_MODULE)


def __getattr__(name: str):
    if name not in _MODULE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_MODULE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
