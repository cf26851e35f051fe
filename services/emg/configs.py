"""Named grasp-detector configurations (features, classifier regularisation, decision rule).

Light on purpose (no scikit-learn import), so command lines can list the names quickly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from services.emg.features import FeatureConfig
from services.emg.labels import SETTLE_S


@dataclass(frozen=True)
class DetectorConfig:
    """Everything that defines a grasp detector apart from its training data."""

    features: FeatureConfig = field(default_factory=FeatureConfig)
    decision: str = "paper"  # default decision rule for this model (see decision.py)
    #: L2 penalty per training window, lambda: LogisticRegression C = 1 / (lambda * n_windows), so
    #: the shrinkage does not depend on how long the calibration was. None:
    #: C = 1 (sklearn's default).
    l2_per_window: float | None = None
    balanced: bool = False  # weight rest and fist windows equally (calibration has more rest)
    #: Training leaves out windows starting less than ``settle_s`` after a prompt change (the
    #: person's reaction time) and ending less than ``lead_s`` before the next one (anticipation)
    #: [s]. Scoring has its own rules (teleop/emg/scoring.py).
    settle_s: float = SETTLE_S
    lead_s: float = 0.0

    def logreg_c(self, n_windows: int) -> float:
        return 1.0 if self.l2_per_window is None else 1.0 / (self.l2_per_window * max(1, n_windows))

    def to_dict(self) -> dict:
        return {
            "features": self.features.to_dict(),
            "decision": self.decision,
            "l2_per_window": self.l2_per_window,
            "balanced": self.balanced,
            "settle_s": self.settle_s,
            "lead_s": self.lead_s,
        }


#: Named configurations. ``paper``: eq. (5)-(11) as written. ``robust``: the same features in log
#: space (a gain change between wearings becomes an offset), strong L2 shrinkage (calibration data
#: is separable, so weak regularisation lets the weights latch onto whichever channel separates
#: best; shrinkage keeps them near the rest-to-fist mean difference), balanced classes, and
#: hysteresis against chatter (chosen before the development/evaluation split, docs/emg.md).
#: ``steady``: robust trained only on the steady middle of each prompt block (1.5 s after a
#: change, 0.5 s before the next: no reaction time or anticipation labelled as the wrong class),
#: deciding with the wider hysteresis; it needs prompt blocks well over 2.5 s (1.5 + 0.5 s and a
#: 0.5 s window), as ``teleop emg calibrate`` records (5 s), not the 2 s squeeze of ``teleop up``'s
#: stream calibration. Chosen on the development participants (docs/emg.md, "Fourth round").
_ROBUST = DetectorConfig(
    features=FeatureConfig(log=True), decision="hysteresis", l2_per_window=0.03, balanced=True
)
CONFIGS: dict[str, DetectorConfig] = {
    "paper": DetectorConfig(),
    "robust": _ROBUST,
    "steady": replace(_ROBUST, decision="hysteresis-wide", settle_s=1.5, lead_s=0.5),
}


def detector_config(name: str) -> DetectorConfig:
    try:
        return CONFIGS[name]
    except KeyError:
        raise ValueError(
            f"unknown configuration {name!r}: choose one of {', '.join(CONFIGS)}"
        ) from None
