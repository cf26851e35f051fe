"""Recalibration after re-wearing: a short labelled recording adapts a model of an earlier wearing.

Putting the band on again moves the electrodes a little and changes the skin contact: the same
squeeze gives other amplitudes, mostly by a gain per channel. A fresh model from 20 s (relax and
squeeze twice, as ``teleop emg calibrate`` prompts) has few blocks to learn from; the old model
knows which channels and features tell a squeeze from rest. Adapting keeps the old model's
standardisation and fits the logistic regression on the new windows with the old weights as the
prior (maximum a posteriori):

    minimise  mean_i c_i * logloss(y_i, z_i . w + b)  +  l2 / 2 * ||w - w_old||^2

over w and b, z = the old scaler's standardised features, c_i balanced class weights (mean 1).
``l2`` is in the same units as ``DetectorConfig.l2_per_window`` (the penalty per training window):
large keeps the old weights and moves only the intercept, 0 forgets them.

The adapted model is then blended with a fresh model of the same configuration fitted on the new
recording alone: the logit is ``(1 - fresh_share)`` times the adapted one plus ``fresh_share``
times the fresh one. Both are linear in the features, so the blend is again one standardisation
and one logistic regression (the fresh weights re-expressed in the old scaler's units). The prior
keeps what the old wearing knew; the fresh fit follows where the new wearing differs more than the
prior lets the weights move. No old recording is needed, so a saved model can be adapted on the
user's machine.
"""

from __future__ import annotations

import copy
import time

import numpy as np
from scipy.optimize import minimize
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline

from common.myo_readings import Segment
from services.emg.model import GraspModel, ModelError, block_cv, labelled_windows, make_pipeline

#: Pull towards the old model's weights, per training window, and the fresh model's share of the
#: blended logit (both chosen on the development participants, docs/emg.md "Recalibration").
ADAPT_L2 = 0.03
FRESH_SHARE = 0.5


def _balanced_weights(y: np.ndarray) -> np.ndarray:
    counts = np.bincount(y, minlength=2).astype(np.float64)
    return (len(y) / (2.0 * counts))[y]


def _fit(
    z: np.ndarray, y: np.ndarray, w_old: np.ndarray, b_old: float, l2: float
) -> tuple[np.ndarray, float]:
    """MAP weights and intercept on standardised windows ``z`` (see the module docstring)."""
    c = _balanced_weights(y) / len(y)

    def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
        w, b = theta[:-1], theta[-1]
        logit = z @ w + b
        # logloss = log(1 + e^logit) - y * logit, stable for either sign.
        loss = np.logaddexp(0.0, logit) - y * logit
        residual = c * (0.5 * (1.0 + np.tanh(0.5 * logit)) - y)  # c * (sigmoid - y)
        dw = w - w_old
        value = float(c @ loss) + 0.5 * l2 * float(dw @ dw)
        grad = np.r_[z.T @ residual + l2 * dw, residual.sum()]
        return value, grad

    result = minimize(objective, np.r_[w_old, b_old], jac=True, method="L-BFGS-B")
    return result.x[:-1], float(result.x[-1])


def _blend(
    x: np.ndarray,
    y: np.ndarray,
    model: GraspModel,
    l2: float,
    fresh_share: float,
) -> tuple[np.ndarray, float]:
    """Weights and intercept, in ``model``'s standardised units, of the adapted model blended
    with a fresh fit on raw features ``x`` (see the module docstring)."""
    scaler, logreg = model.pipeline[0], model.pipeline[-1]
    w_old, b_old = np.asarray(logreg.coef_[0], dtype=np.float64), float(logreg.intercept_[0])
    w, b = _fit(scaler.transform(x), y, w_old, b_old, l2)
    if fresh_share == 0:
        return w, b
    fresh = make_pipeline(model.config, len(y)).fit(x, y)
    mean, scale = fresh[0].mean_, fresh[0].scale_
    w_fresh, b_fresh = fresh[-1].coef_[0], float(fresh[-1].intercept_[0])
    # w_f . (x - mean_f) / scale_f + b_f with x = mean_old + scale_old * z.
    w_f = w_fresh * scaler.scale_ / scale
    b_f = b_fresh + float(w_fresh @ ((scaler.mean_ - mean) / scale))
    return (1 - fresh_share) * w + fresh_share * w_f, (1 - fresh_share) * b + fresh_share * b_f


def _logreg(like: LogisticRegression, w: np.ndarray, b: float) -> LogisticRegression:
    """A fitted LogisticRegression with ``like``'s settings and the given parameters."""
    out = copy.deepcopy(like)
    out.coef_, out.intercept_ = w[None, :].copy(), np.array([b])
    return out


def adapt(
    model: GraspModel,
    segments: list[Segment],
    l2: float = ADAPT_L2,
    sources: list[str] | None = None,
    cross_validate: bool = True,
    fresh_share: float = FRESH_SHARE,
) -> GraspModel:
    """``model`` adapted to the labelled ``segments`` of a new wearing (ModelError if unusable)."""
    if not segments:
        raise ModelError("no adaptation data")
    if any(
        abs(s.sample_rate_hz - model.sample_rate_hz) > 0.01 * model.sample_rate_hz for s in segments
    ):
        raise ModelError(f"adaptation data is not at the model's {model.sample_rate_hz:g} Hz")
    if not l2 >= 0:
        raise ModelError(f"adaptation l2 must be >= 0, got {l2}")
    if not 0 <= fresh_share <= 1:
        raise ModelError(f"fresh_share must be in [0, 1], got {fresh_share}")
    config = model.config
    x, y, groups = labelled_windows(segments, model.features, config.settle_s, config.lead_s)
    counts = {"rest": int((y == 0).sum()), "fist": int((y == 1).sum())}
    if min(counts.values()) == 0:
        raise ModelError(
            "adaptation data has no scored "
            f"{' or '.join(k for k, v in counts.items() if v == 0)} windows"
        )
    scaler, logreg = model.pipeline[0], model.pipeline[-1]
    w, b = _blend(x, y, model, l2, fresh_share)

    def fit_predict(xf: np.ndarray, yf: np.ndarray, xt: np.ndarray) -> np.ndarray:
        wf, bf = _blend(xf, yf, model, l2, fresh_share)
        return (scaler.transform(xt) @ wf + bf > 0).astype(np.int64)

    cv, folds = block_cv(x, y, groups, fit_predict) if cross_validate else (None, 0)
    metadata = copy.deepcopy(model.metadata)
    metadata["adaptation"] = {
        "sources": sources or sorted({s.name for s in segments}),
        "l2_to_model": l2,
        "fresh_share": fresh_share,
        "duration_s": round(sum(s.duration_s for s in segments), 3),
        "windows": counts,
        "adapted_from": model.metadata["training"]["sources"],
    }
    metadata |= {
        "cv_balanced_accuracy": cv,
        "cv_folds": folds,
        "created_unix_s": round(time.time(), 3),
    }
    pipeline = Pipeline(
        [
            (model.pipeline.steps[0][0], copy.deepcopy(scaler)),
            (model.pipeline.steps[-1][0], _logreg(logreg, w, b)),
        ]
    )
    return GraspModel(pipeline, model.features, metadata)
