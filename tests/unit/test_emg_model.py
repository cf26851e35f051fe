"""Grasp model: skops round trip, metadata, refusal of mismatched or tampered models."""

import json

import numpy as np
import pytest
import skops.io as sio

from common.myo_readings import Segment, load_session
from services.emg.configs import CONFIGS
from services.emg.features import window_features
from services.emg.model import (
    GraspModel,
    ModelError,
    StreamSpec,
    dumps,
    labelled_windows,
    load,
    loads,
    save,
    train,
)
from tests.emg_data import session_dir


@pytest.fixture(scope="module")
def session():
    return load_session(session_dir("10000-1"))


@pytest.mark.parametrize("name", ["paper", "robust", "steady"])
def test_round_trip_through_skops(session, tmp_path, name):
    model = train(list(session.segments), CONFIGS[name], sources=[session.name])
    path = tmp_path / "grasp.skops"
    save(model, path)
    again = load(path, expect=StreamSpec(200.0, 8))
    assert again.metadata == model.metadata
    x = window_features(session.segments[1].emg, again.features)
    np.testing.assert_allclose(again.probabilities(x), model.probabilities(x))
    # The per-window fast path computes the same probability as the pipeline.
    fast = np.array([again.probability(row) for row in x[:200]])
    np.testing.assert_allclose(fast, again.probabilities(x[:200]), rtol=1e-9, atol=1e-12)

    m = again.metadata
    assert m["feature_names"][:3] == (
        ["mav_ch1", "wl_ch1", "rms_ch1"]
        if name == "paper"
        else ["log1p_mav_ch1", "log1p_wl_ch1", "log1p_rms_ch1"]
    )
    assert (m["window"], m["hop"], m["sample_rate_hz"], m["channels"]) == (100, 10, 200.0, 8)
    assert m["training"]["sources"] == ["10000-1"] and m["training"]["windows"]["fist"] > 100
    assert 0.9 < m["cv_balanced_accuracy"] <= 1.0 and m["cv_folds"] == 5
    assert m["decision"] == CONFIGS[name].decision
    # What adaptation needs from the configuration comes back from the file.
    assert again.config == CONFIGS[name]


def test_model_for_another_stream_is_refused(session):
    data = dumps(train(list(session.segments)))
    with pytest.raises(ModelError, match="trained at 200 Hz, stream runs at 100 Hz"):
        loads(data, expect=StreamSpec(sample_rate_hz=100.0))
    with pytest.raises(ModelError, match="expects 8 channels, stream has 4"):
        loads(data, expect=StreamSpec(channels=4))


def test_inconsistent_or_foreign_files_are_refused(session):
    model = train(list(session.segments))
    tampered = dict(model.metadata, feature_names=model.metadata["feature_names"][::-1])
    with pytest.raises(ModelError, match="feature_names"):
        loads(sio.dumps({"metadata": json.dumps(tampered), "pipeline": model.pipeline}))
    with pytest.raises(ModelError, match="cannot read model"):
        loads(b"not a zip file")
    with pytest.raises(ModelError, match="untrusted types"):
        loads(
            sio.dumps(
                {"metadata": json.dumps(model.metadata), "pipeline": model.pipeline, "f": np.mean}
            )
        )
    with pytest.raises(ModelError, match="pipeline must be"):
        GraspModel(model.pipeline[-1], model.features, model.metadata)


def test_training_needs_both_classes():
    rest = Segment("rest", np.zeros((1000, 8), np.int16), np.zeros(1000, bool))
    with pytest.raises(ModelError, match="no scored fist windows"):
        train([rest])


def test_cross_validation_groups_are_label_blocks(session):
    x, y, groups = labelled_windows([session.segments[1]], CONFIGS["paper"].features)
    # 7.txt alternates six rest and six fist blocks: 12 groups, each of one label.
    assert len(np.unique(groups)) == 12
    assert all(len(np.unique(y[groups == g])) == 1 for g in np.unique(groups))
    # steady trains on the middle of each block only: the same blocks, fewer windows.
    steady = CONFIGS["steady"]
    xs, ys, gs = labelled_windows(
        [session.segments[1]], steady.features, steady.settle_s, steady.lead_s
    )
    assert len(np.unique(gs)) == 12 and len(ys) < len(y)


def test_adaptation_keeps_the_old_weights_as_prior_and_saves_as_a_model(session, tmp_path):
    from services.emg.adaptation import adapt
    from teleop.emg.bench import recalibration_part

    model = train(list(session.segments), CONFIGS["robust"], sources=[session.name])
    new = load_session(session_dir("10000-2"))
    calibration, _ = recalibration_part(new)
    # A gain change of the new wearing (the band put on again): the adaptation sees it.
    louder = Segment(
        "louder",
        np.clip(calibration.emg * 2, -128, 127).astype(np.int16),
        calibration.grip,
        since_change=calibration.since_change,
    )
    old_w = model.pipeline[-1].coef_[0]
    stiff = adapt(model, [louder], l2=1e6, cross_validate=False, fresh_share=0.0)
    np.testing.assert_allclose(
        stiff.pipeline[-1].coef_[0], old_w, atol=1e-3
    )  # only the intercept moves
    assert stiff.pipeline[-1].intercept_[0] != pytest.approx(
        model.pipeline[-1].intercept_[0], abs=1e-3
    )
    # The blend: half the adapted logit, half that of a fresh model of the new recording alone.
    x = window_features(louder.emg, model.features)
    prior = adapt(model, [louder], cross_validate=False, fresh_share=0.0)
    fresh = train([louder], model.config, cross_validate=False)
    half = adapt(model, [louder], cross_validate=False, fresh_share=0.5)
    np.testing.assert_allclose(
        half.pipeline.decision_function(x),
        0.5 * (prior.pipeline.decision_function(x) + fresh.pipeline.decision_function(x)),
        rtol=1e-9,
        atol=1e-9,
    )
    only_fresh = adapt(model, [louder], cross_validate=False, fresh_share=1.0)
    np.testing.assert_allclose(
        only_fresh.pipeline.decision_function(x), fresh.pipeline.decision_function(x), atol=1e-9
    )
    with pytest.raises(ModelError, match="fresh_share"):
        adapt(model, [louder], fresh_share=1.5)
    adapted = adapt(model, [louder], sources=["10000-2 start"])
    assert adapted.metadata["adaptation"]["fresh_share"] == 0.5
    assert np.linalg.norm(adapted.pipeline[-1].coef_[0] - old_w) > 1e-3
    m = adapted.metadata
    assert m["adaptation"]["sources"] == ["10000-2 start"] and m["adaptation"]["adapted_from"] == [
        "10000-1"
    ]
    assert (
        m["adaptation"]["windows"]["fist"] > 0
        and m["cv_folds"] == 2
        and 0.5 <= m["cv_balanced_accuracy"] <= 1.0
    )
    path = tmp_path / "adapted.skops"
    save(adapted, path)
    again = load(path, expect=StreamSpec(200.0, 8))
    x = window_features(louder.emg, again.features)
    np.testing.assert_allclose(again.probabilities(x), adapted.probabilities(x))
    # The adapted model tells the louder squeezes from rest.
    y = louder.grip[np.arange(len(x)) * 10 + 99]
    assert np.mean((again.probabilities(x) > 0.5) == y) > 0.9
    rest = Segment("rest", np.zeros((1000, 8), np.int16), np.zeros(1000, bool))
    with pytest.raises(ModelError, match="no scored fist windows"):
        adapt(model, [rest])


def test_calibrate_refuses_an_unusable_model_to_adapt_before_recording(tmp_path):
    from typer.testing import CliRunner

    from teleop.emg.cli import emg_app

    (tmp_path / "bad.skops").write_bytes(b"not a model")
    for path, why in (
        (tmp_path / "none.skops", "cannot read model file"),
        (tmp_path / "bad.skops", "cannot read model"),
    ):
        result = CliRunner().invoke(
            emg_app, ["calibrate", "--adapt", str(path), "-m", "peer", "--no-multicast-scouting"]
        )
        assert result.exit_code == 2 and why in result.output, result.output
