"""A grasp model of one arm on the other: the forearm band's channels are mirrored around the arm.

The Myo's pods go round the band in one sense about its x axis (along the forearm, distally). Worn
the same way on the left forearm (logo pod on the back of the forearm, x towards the wrist), the
ring runs over the muscles in the opposite sense: the left arm's pod k lies over the muscle under
the right arm's pod 2·LOGO_POD - k (mod 8), the logo pod and the one opposite it staying put.

The features (MAV, WL, RMS per channel, eq. 5-8) are computed channel by channel, so reordering the
channels reorders the 24-D vector block-wise and nothing else. A model of one arm therefore serves
the other exactly with its per-feature parameters (the scaler's means and scales, the logistic
regression's weights) permuted the same way: :func:`for_arm`. The shared recordings
(``myo-readings``) are of right forearms: a model trained on them carries ``arm: right``; one
trained or adapted on the user's own arm (``teleop emg calibrate --arm``, the stream calibration)
carries the user's. Which pod carries the logo is not in the protocol; pod 4 of 1-8 is what a
public Myo visualisation draws (docs/devices.md, "The left arm", measures what a wrong guess
costs).
"""

from __future__ import annotations

import copy

import numpy as np
from sklearn.pipeline import Pipeline

from common.arm_model import ArmSide
from services.emg.model import GraspModel

#: Index (0-based, stream order) of the pod with the logo, on the mirror plane of the two arms.
LOGO_POD = 3


def mirrored_channels(channels: int = 8, logo_pod: int = LOGO_POD) -> np.ndarray:
    """For each channel on one arm, the other arm's channel over the same muscle (an involution)."""
    return (2 * logo_pod - np.arange(channels)) % channels


def feature_permutation(model: GraspModel, logo_pod: int = LOGO_POD) -> np.ndarray:
    """The channel mirror as a permutation of the model's feature vector (channel-major, eq. 8)."""
    per_channel = len(model.features.features)
    channel = mirrored_channels(model.channels, logo_pod)
    return (channel[:, None] * per_channel + np.arange(per_channel)[None, :]).ravel()


def model_arm(model: GraspModel) -> ArmSide:
    """The arm the model's training data was recorded on (models before the field: right)."""
    return model.metadata.get("arm", "right")


def for_arm(model: GraspModel, arm: ArmSide, logo_pod: int = LOGO_POD) -> GraspModel:
    """``model`` for a band on ``arm``: itself if trained on that arm, else mirrored (its
    per-feature parameters permuted by :func:`feature_permutation`)."""
    if model_arm(model) == arm:
        return model
    perm = feature_permutation(model, logo_pod)
    scaler, logreg = copy.deepcopy(model.pipeline[0]), copy.deepcopy(model.pipeline[-1])
    scaler.mean_, scaler.scale_ = scaler.mean_[perm], scaler.scale_[perm]
    if getattr(scaler, "var_", None) is not None:
        scaler.var_ = scaler.var_[perm]
    logreg.coef_ = logreg.coef_[:, perm]
    metadata = copy.deepcopy(model.metadata)
    metadata["arm"] = arm
    metadata["mirrored_from"] = {"arm": model_arm(model), "logo_pod": logo_pod}
    pipeline = Pipeline(
        [(model.pipeline.steps[0][0], scaler), (model.pipeline.steps[-1][0], logreg)]
    )
    return GraspModel(pipeline, model.features, metadata)
