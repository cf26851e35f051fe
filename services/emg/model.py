"""The grasp classifier: scaling + logistic regression (paper eq. 9-10), saved with skops.

A :class:`GraspModel` is the fitted scikit-learn pipeline together with the feature configuration
it was trained on and metadata (feature order, window, hop, sample rate, channel count, training
data summary, cross-validated score). Loading checks all of it, and refuses a model whose sample
rate or channel count does not match the stream it is meant for.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sklearn
import skops.io as sio
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import balanced_accuracy_score
from sklearn.model_selection import StratifiedGroupKFold
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler

from common.myo_readings import Segment
from services.emg.configs import DetectorConfig
from services.emg.features import FeatureConfig, window_features
from services.emg.labels import FIST, SETTLE_S, UNSCORED, window_targets

FORMAT = "armband-teleop/emg-grasp-model"
FORMAT_VERSION = 1
#: Relative sample-rate mismatch between model and stream that is still accepted.
SAMPLE_RATE_TOLERANCE = 0.01
#: The only types a model file may contain besides skops' built-in trusted ones.
TRUSTED_TYPES = (
    "sklearn.pipeline.Pipeline",
    "sklearn.preprocessing._data.StandardScaler",
    "sklearn.linear_model._logistic.LogisticRegression",
)
MAX_CV_FOLDS = 5


class ModelError(ValueError):
    """A model that cannot be used: unreadable, inconsistent, or for another stream."""


@dataclass(frozen=True)
class StreamSpec:
    """What the EMG stream delivers."""

    sample_rate_hz: float = 200.0
    channels: int = 8


@dataclass
class GraspModel:
    """A fitted pipeline with its feature configuration and metadata."""

    pipeline: Pipeline
    features: FeatureConfig
    metadata: dict

    def __post_init__(self) -> None:
        _check_consistent(self.pipeline, self.features, self.metadata)
        scaler, logreg = self.pipeline[0], self.pipeline[-1]
        # Parameters of the fitted pipeline, for the per-window hot path (see probability()).
        self._mean = np.asarray(scaler.mean_, dtype=np.float64)
        self._scale = np.asarray(scaler.scale_, dtype=np.float64)
        self._coef = np.asarray(logreg.coef_[0], dtype=np.float64)
        self._intercept = float(logreg.intercept_[0])

    @property
    def sample_rate_hz(self) -> float:
        return float(self.metadata["sample_rate_hz"])

    @property
    def channels(self) -> int:
        return int(self.metadata["channels"])

    @property
    def decision(self) -> str:
        return str(self.metadata.get("decision", "paper"))

    @property
    def config(self) -> DetectorConfig:
        """The detector configuration the model was trained with (as far as its metadata says)."""
        m = self.metadata
        return DetectorConfig(
            features=self.features,
            decision=self.decision,
            l2_per_window=m.get("l2_per_window"),
            balanced=bool(m.get("balanced", False)),
            settle_s=float(m.get("settle_s", SETTLE_S)),
            lead_s=float(m.get("lead_s", 0.0)),
        )

    @property
    def decision_period_s(self) -> float:
        return self.features.hop / self.sample_rate_hz

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """P(contraction | X) for each row of a feature matrix (eq. 9), via the pipeline."""
        if len(features) == 0:
            return np.zeros(0)
        return self.pipeline.predict_proba(features)[:, 1]

    def probability(self, features: np.ndarray) -> float:
        """P(contraction | X) of one feature vector.

        Same arithmetic as the pipeline (standardise, W^T X + b, logistic), without
        scikit-learn's per-call input validation, which costs about 0.5 ms per call.
        """
        z = float(((features - self._mean) / self._scale) @ self._coef) + self._intercept
        return 1.0 / (1.0 + math.exp(-z)) if z >= 0 else math.exp(z) / (1.0 + math.exp(z))

    def check_stream(self, spec: StreamSpec) -> None:
        """Raise ModelError unless this model was trained for ``spec``'s stream."""
        if self.channels != spec.channels:
            raise ModelError(f"model expects {self.channels} channels, stream has {spec.channels}")
        if (
            abs(self.sample_rate_hz - spec.sample_rate_hz)
            > SAMPLE_RATE_TOLERANCE * spec.sample_rate_hz
        ):
            raise ModelError(
                f"model was trained at {self.sample_rate_hz:g} Hz, "
                f"stream runs at {spec.sample_rate_hz:g} Hz"
            )


def labelled_windows(
    segments: list[Segment], config: FeatureConfig, settle_s: float = SETTLE_S, lead_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features X, labels y (1 = fist) and block ids of every labelled window of ``segments``
    (``settle_s``, ``lead_s``: see :func:`services.emg.labels.window_targets`).

    Windows overlap, so cross-validation must split by block (a run of one label in one
    segment), never by window.
    """
    xs, ys, groups = [], [], []
    next_group = 0
    for segment in segments:
        targets = window_targets(segment, config, settle_s, lead_s)
        keep = targets != UNSCORED
        if not keep.any():
            continue
        feats = window_features(segment.emg, config)
        # A new block starts wherever the window label changes (unscored windows separate blocks).
        block = np.cumsum(np.r_[True, targets[1:] != targets[:-1]]) + next_group
        xs.append(feats[keep])
        ys.append((targets[keep] == FIST).astype(np.int64))
        groups.append(block[keep])
        next_group = int(block[-1]) + 1
    if not xs:
        return np.zeros((0, len(config.names()))), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(groups)


def make_pipeline(config: DetectorConfig, n_windows: int) -> Pipeline:
    return Pipeline(
        [
            ("scale", StandardScaler()),
            (
                "logreg",
                LogisticRegression(
                    C=config.logreg_c(n_windows),
                    class_weight="balanced" if config.balanced else None,
                    max_iter=1000,
                ),
            ),
        ]
    )


def block_cv(
    x: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    fit_predict: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
) -> tuple[float | None, int]:
    """Block-wise cross-validated balanced accuracy of ``fit_predict(x_train, y_train, x_test)``
    (predicted labels of x_test), and the number of folds; None with too few blocks per class."""
    blocks_per_class = min(len(np.unique(groups[y == c])) for c in (0, 1))
    folds = min(MAX_CV_FOLDS, blocks_per_class)
    if folds < 2:
        return None, 0
    scores = [
        balanced_accuracy_score(y[test], fit_predict(x[fit], y[fit], x[test]))
        for fit, test in StratifiedGroupKFold(n_splits=folds).split(x, y, groups)
    ]
    return float(np.mean(scores)), folds


def train(
    segments: list[Segment],
    config: DetectorConfig = DetectorConfig(),
    sources: list[str] | None = None,
    cross_validate: bool = True,
    arm: str = "right",
) -> GraspModel:
    """Fit a model on the scored windows of labelled segments (all at one sample rate), recorded
    on the forearm of ``arm`` (``services.emg.laterality``; the shared recordings: right)."""
    if not segments:
        raise ModelError("no training data")
    rates = {s.sample_rate_hz for s in segments}
    if len(rates) != 1:
        raise ModelError(f"training segments have different sample rates: {sorted(rates)}")
    x, y, groups = labelled_windows(segments, config.features, config.settle_s, config.lead_s)
    counts = {"rest": int((y == 0).sum()), "fist": int((y == 1).sum())}
    if min(counts.values()) == 0:
        missing = [k for k, v in counts.items() if v == 0]
        raise ModelError(f"training data has no scored {' or '.join(missing)} windows")
    pipeline = make_pipeline(config, len(y)).fit(x, y)
    cv, folds = (
        block_cv(
            x, y, groups, lambda xf, yf, xt: make_pipeline(config, len(y)).fit(xf, yf).predict(xt)
        )
        if cross_validate
        else (None, 0)
    )
    fc = config.features
    metadata = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "feature_names": fc.names(),
        "features": fc.to_dict(),
        "window": fc.window,
        "hop": fc.hop,
        "sample_rate_hz": float(rates.pop()),
        "channels": fc.channels,
        "arm": arm,
        "decision": config.decision,
        "l2_per_window": config.l2_per_window,
        "logreg_c": config.logreg_c(len(y)),
        "balanced": config.balanced,
        "settle_s": config.settle_s,
        "lead_s": config.lead_s,
        "training": {
            "sources": sources or sorted({s.name for s in segments}),
            "segments": len(segments),
            "duration_s": round(sum(s.duration_s for s in segments), 3),
            "windows": counts,
        },
        "cv_balanced_accuracy": cv,
        "cv_folds": folds,
        "created_unix_s": round(time.time(), 3),
        "sklearn_version": sklearn.__version__,
    }
    return GraspModel(pipeline, fc, metadata)


def _check_consistent(pipeline: object, features: FeatureConfig, metadata: dict) -> None:
    """Raise ModelError unless pipeline, feature configuration and metadata agree."""
    if metadata.get("format") != FORMAT or metadata.get("format_version") != FORMAT_VERSION:
        raise ModelError(f"not a {FORMAT} v{FORMAT_VERSION} model")
    if not (
        isinstance(pipeline, Pipeline)
        and len(pipeline.steps) == 2
        and isinstance(pipeline[0], StandardScaler)
        and isinstance(pipeline[-1], LogisticRegression)
    ):
        raise ModelError("pipeline must be StandardScaler + LogisticRegression")
    names = features.names()
    if metadata.get("feature_names") != names:
        raise ModelError("metadata feature_names do not match the feature configuration")
    if (metadata.get("window"), metadata.get("hop"), metadata.get("channels")) != (
        features.window,
        features.hop,
        features.channels,
    ):
        raise ModelError("metadata window/hop/channels do not match the feature configuration")
    rate = metadata.get("sample_rate_hz")
    if not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
        raise ModelError(f"invalid sample_rate_hz {rate!r}")
    logreg = pipeline[-1]
    if getattr(logreg, "n_features_in_", None) != len(names) or list(
        getattr(logreg, "classes_", [])
    ) != [0, 1]:
        raise ModelError(
            "fitted pipeline does not match the feature names or the classes (0 rest, 1 fist)"
        )
    params = [pipeline[0].mean_, pipeline[0].scale_, logreg.coef_, logreg.intercept_]
    if not all(np.all(np.isfinite(p)) for p in params) or np.any(pipeline[0].scale_ <= 0):
        raise ModelError("model parameters are not finite")


def dumps(model: GraspModel) -> bytes:
    """skops bytes of the model (pipeline + metadata as JSON text)."""
    return sio.dumps({"metadata": json.dumps(model.metadata), "pipeline": model.pipeline})


def loads(data: bytes, expect: StreamSpec | None = None) -> GraspModel:
    """Load skops bytes, refusing unknown types, inconsistent metadata or another stream."""
    try:
        untrusted = set(sio.get_untrusted_types(data=data)) - set(TRUSTED_TYPES)
        if untrusted:
            raise ModelError(f"model contains untrusted types: {sorted(untrusted)}")
        obj = sio.loads(data, trusted=list(TRUSTED_TYPES))
        metadata = json.loads(obj["metadata"])
        model = GraspModel(obj["pipeline"], FeatureConfig.from_dict(metadata["features"]), metadata)
    except ModelError:
        raise
    except Exception as exc:  # skops/zip/json/KeyError/TypeError: all mean "not a usable model"
        raise ModelError(f"cannot read model: {type(exc).__name__}: {exc}") from exc
    if expect is not None:
        model.check_stream(expect)
    return model


def save(model: GraspModel, path: str | Path) -> None:
    Path(path).write_bytes(dumps(model))


def load(path: str | Path, expect: StreamSpec | None = None) -> GraspModel:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read model file {path}: {exc}") from exc
    return loads(data, expect)
