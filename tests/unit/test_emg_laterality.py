"""A grasp model of the right forearm (the shared recordings) on a left forearm: the channels are
mirrored around the arm, and the model with its per-feature parameters permuted decides exactly
as the original does on the right arm."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from common.arm_model import ArmModel
from common.myo_readings import Segment, load_session
from services.emg.configs import CONFIGS
from services.emg.features import window_features
from services.emg.laterality import feature_permutation, for_arm, mirrored_channels, model_arm
from services.emg.model import dumps, loads, train
from services.emg.params import EmgParams
from services.emg.stream import GraspStream
from sim.paths import SampledPath
from sim.script import OperatorScript
from sim.virtual import VirtualOperator
from tests.emg_data import session_dir


@pytest.fixture(scope="module")
def session():
    return load_session(session_dir("10000-1"))


@pytest.fixture(scope="module")
def right_model(session):
    return train(list(session.segments), CONFIGS["paper"], sources=[session.name])


def mirrored(segment: Segment) -> Segment:
    """The same contractions as a left forearm's band would record them."""
    return Segment(segment.name, segment.emg[:, mirrored_channels()], segment.grip)


def decisions(model, emg: np.ndarray) -> list[tuple[float, bool]]:
    stream = GraspStream()
    stream.set_model(model)
    stamps = np.arange(len(emg), dtype=np.int64) * 5_000_000
    out = []
    for start in range(0, len(emg), 2):  # 2-sample frames, as the Myo sends them
        out += [
            (d.probability, d.closed)
            for d in stream.push(emg[start : start + 2], stamps[start : start + 2])
        ]
    return out


def test_the_mirror_is_an_involution_fixing_the_logo_pod_and_the_one_opposite():
    perm = mirrored_channels()
    assert perm.tolist() == [6, 5, 4, 3, 2, 1, 0, 7]
    assert perm[perm].tolist() == list(range(8))


def test_a_right_model_mirrored_decides_on_a_left_arm_exactly_as_on_the_right(session, right_model):
    assert model_arm(right_model) == "right"
    left_model = for_arm(right_model, "left")
    assert model_arm(left_model) == "left" and for_arm(left_model, "left") is left_model
    segment = max(session.segments, key=lambda s: s.grip.sum())
    features = window_features(segment.emg, right_model.features)
    left_features = window_features(mirrored(segment).emg, right_model.features)
    # the features are per channel: the mirror permutes the 24-D vector block-wise
    np.testing.assert_array_equal(left_features, features[:, feature_permutation(right_model)])
    p_right = right_model.probabilities(features)
    np.testing.assert_allclose(left_model.probabilities(left_features), p_right, atol=1e-12)
    assert 0.05 < np.mean(p_right > 0.5) < 0.95  # both classes occur: the check has teeth
    # through the streaming detector (hot path, decision rule), frame by frame
    right = decisions(right_model, segment.emg)
    left = decisions(left_model, mirrored(segment).emg)
    assert [c for _, c in left] == [c for _, c in right] and any(c for _, c in right)
    np.testing.assert_allclose([p for p, _ in left], [p for p, _ in right], atol=1e-9)
    # unmirrored, the right model sees the muscles on the wrong pods
    assert not np.allclose(right_model.probabilities(left_features), p_right, atol=1e-3)


def test_the_mirrored_model_saves_and_loads_with_its_arm(right_model):
    left_model = for_arm(right_model, "left")
    loaded = loads(dumps(left_model))
    assert model_arm(loaded) == "left"
    assert loaded.metadata["mirrored_from"] == {"arm": "right", "logo_pod": 3}
    back = for_arm(loaded, "right")  # mirrored twice: the original parameters
    np.testing.assert_allclose(back.pipeline[-1].coef_, right_model.pipeline[-1].coef_)
    np.testing.assert_allclose(back.pipeline[0].mean_, right_model.pipeline[0].mean_)


def test_the_world_and_the_emg_service_agree_on_the_left_forearm():
    """The left-armed virtual operator's EMG (the world's own mirror, sim.laterality) through a
    model of the right-armed one's, mirrored by the emg service's rule, gives the right-armed
    operator's decisions."""
    # the script's squeezes (calibration, the path's middle third) on a still arm
    script = OperatorScript(ArmModel(), SampledPath(np.array([0.0, 6.0]), np.zeros((2, 3))))
    emg = {}
    for side in ("right", "left"):
        clock = np.array([10**18])
        device = VirtualOperator(script, "ideal", 2, clock.item, arm_side=side)
        device.connect()
        chunks = []
        while clock[0] < device.t0_ns + 12 * 10**9:
            clock += 10_000_000
            chunks += [c.samples for c in device.read().emg]
        emg[side] = np.concatenate(chunks)
    grip = script.grip_intent(np.arange(len(emg["right"])) / 200.0)
    right_model = train([Segment("right", emg["right"], grip)], CONFIGS["paper"])
    right = decisions(right_model, emg["right"])
    left = decisions(for_arm(right_model, "left"), emg["left"])
    assert len(right) > 100 and [c for _, c in left] == [c for _, c in right]
    assert any(c for _, c in right) and not all(c for _, c in right)
    np.testing.assert_allclose([p for p, _ in left], [p for p, _ in right], atol=1e-9)


def test_the_emg_service_takes_only_a_side():
    assert EmgParams().arm == "right" and EmgParams(arm="left").arm == "left"
    with pytest.raises(ValidationError):
        EmgParams(arm="both")
