"""Scoring rules, decision rules, the bench protocols and the streaming detector."""

import numpy as np
import pytest

from common.myo_readings import Segment, Session, load_session
from services.emg.calibration import (
    StreamCalibrator,
    label_by_schedule,
    parse_plan,
    prompt_schedule,
)
from services.emg.configs import CONFIGS
from services.emg.decision import HysteresisDecision, PaperDecision, make_decision, run
from services.emg.features import FeatureConfig
from services.emg.labels import window_targets as training_targets
from services.emg.model import train
from services.emg.stream import GraspStream, RingBuffer, sample_times_ns
from teleop.emg.bench import cross_session, decide, recalibration_part, run_protocol, within_session
from teleop.emg.scoring import (
    CEILING,
    FIST,
    REST,
    UNSCORED,
    activation,
    aligned_labels,
    score_session,
    session_labels,
    session_levels,
    window_targets,
)
from tests.emg_data import session_dir

CFG = FeatureConfig(window=100, hop=10)


def step_segment(rest_s=3.0, fist_s=3.0, rate=200.0, seed=0):
    """Rest then fist, with the muscle switching on 0.2 s after the label."""
    rng = np.random.default_rng(seed)
    n_rest, n_fist = int(rest_s * rate), int(fist_s * rate)
    grip = np.r_[np.zeros(n_rest, bool), np.ones(n_fist, bool)]
    amplitude = np.where(np.arange(len(grip)) >= n_rest + 40, 40.0, 2.0)
    emg = np.clip(
        np.round(rng.standard_normal((len(grip), 8)) * amplitude[:, None]), -128, 127
    ).astype(np.int16)
    return Segment("step", emg, grip, rate)


def test_window_targets_follow_the_settle_rule():
    seg = step_segment()
    t = window_targets(seg, CFG)
    starts = np.arange(len(t)) * 10
    ends = starts + 99
    # Rest windows before the change (no earlier change: settled from the start).
    assert np.all(t[ends < 600] == REST)
    # Windows containing the change, or starting < 0.5 s after it, are not scored.
    assert np.all(t[(ends >= 600) & (starts < 700)] == UNSCORED)
    assert np.all(t[starts >= 700] == FIST)


def test_training_targets_can_leave_out_the_reaction_and_the_anticipation():
    seg = step_segment()
    t = training_targets(seg, CFG, settle_s=1.5, lead_s=0.5)
    starts = np.arange(len(t)) * 10
    ends = starts + 99
    # Rest windows ending less than 0.5 s before the change (sample 600) are left out...
    assert np.all(t[ends < 500] == REST) and np.all(t[(ends >= 500) & (starts < 900)] == UNSCORED)
    # ...fist windows start 1.5 s after it; the last block has no next change to anticipate.
    assert np.all(t[starts >= 900] == FIST) and t[-1] == FIST


def test_onset_latency_and_rates():
    seg = step_segment()
    n = len(window_targets(seg, CFG))
    ends = np.arange(n) * 10 + 99
    closed = ends >= 680  # closes at sample 680; the muscle onset is at about 640 + smoothing
    score = score_session("s", [seg], [closed], CFG)
    assert score.balanced_accuracy == 1.0 and score.false_close_rate == 0.0
    level = activation(seg.emg, 200.0)
    midpoint = 0.5 * (np.median(level[:600]) + np.median(level[600:]))
    onset = 600 + int(np.argmax(level[600:] >= midpoint))
    assert 640 <= onset <= 650
    assert score.onset_latency_ms == (689 - onset) * 5.0  # first window end >= 680 is 689
    assert score.onsets == 1 and score.missed_onsets == 0
    never = score_session("s", [seg], [np.zeros(n, bool)], CFG)
    assert (
        never.balanced_accuracy == 0.5
        and never.missed_onsets == 1
        and never.onset_latency_ms is None
    )
    # Errors split by window start: fist windows starting 0.5-1.5 s after the change (starts
    # 700..890) against the rest windows (starts
    # 0..500) and the later fist windows (starts 900..1100).
    assert score.reaction_error_rate == 0.0 and score.steady_error_rate == 0.0
    assert never.reaction_error_rate == 1.0 and never.steady_error_rate == pytest.approx(
        21 / (51 + 21)
    )
    always = score_session("s", [seg], [np.ones(n, bool)], CFG)
    assert always.false_close_rate == 1.0


def test_hysteresis_removes_chatter_but_follows_clear_changes():
    p = np.array([0.1, 0.55, 0.45, 0.55, 0.9, 0.45, 0.5, 0.3, 0.1, 0.8, 0.1, 0.1])
    np.testing.assert_array_equal(run(PaperDecision(), p), p > 0.5)
    h = run(HysteresisDecision(close_above=0.6, open_below=0.4, min_dwell=2), p)
    # Closes at the first clear squeeze, holds through 0.45/0.5, opens below 0.4; then the
    # 0.8 blip closes it and the dwell keeps it closed for 2 decisions.
    np.testing.assert_array_equal(h, [0, 0, 0, 0, 1, 1, 1, 0, 0, 1, 1, 0])
    assert make_decision("hysteresis", 0.05, min_dwell_s=0.1).min_dwell == 2
    wide = make_decision("hysteresis-wide", 0.05)
    assert (wide.close_above, wide.open_below, wide.min_dwell) == (0.7, 0.3, 2)
    # 0.65 does not close it; once closed, 0.35 does not open it.
    np.testing.assert_array_equal(
        run(wide, np.array([0.65, 0.8, 0.35, 0.35, 0.2])), [0, 1, 1, 1, 0]
    )
    with pytest.raises(ValueError, match="unknown decision"):
        make_decision("vote", 0.05)


def blocks_segment(muscle_lag_s=1.0, weak_block=None, blocks=5, rate=200.0, seed=1):
    """Prompts rest/fist every 5 s (``blocks`` of them, from rest), the muscle following each change
    ``muscle_lag_s`` late; in prompt block ``weak_block``
    (a fist block) the person does not squeeze."""
    rng = np.random.default_rng(seed)
    block = int(5 * rate)
    grip = np.repeat(np.arange(blocks) % 2 == 1, block)
    lag = int(muscle_lag_s * rate)
    muscle = np.r_[np.zeros(lag, bool), grip[:-lag]] if lag else grip.copy()
    if weak_block is not None:
        muscle[weak_block * block + lag : (weak_block + 1) * block + lag] = False
    amplitude = np.where(muscle, 40.0, 2.0)
    emg = np.clip(
        np.round(rng.standard_normal((len(grip), 8)) * amplitude[:, None]), -128, 127
    ).astype(np.int16)
    return Segment("blocks", emg, grip, rate), muscle


def test_aligned_labels_follow_the_muscle_and_drop_blocks_without_a_change():
    seg, muscle = blocks_segment(muscle_lag_s=1.0)
    levels, midpoint = session_levels([seg])
    labels = aligned_labels(seg, levels[0], midpoint)
    changes = np.flatnonzero(labels.grip[1:] != labels.grip[:-1]) + 1
    # The muscle changes 1 s (200 samples) after each prompt; the envelope crosses within 50 ms.
    assert np.all(
        (changes >= np.array([1000, 2000, 3000, 4000]) + 200)
        & (changes <= np.array([1000, 2000, 3000, 4000]) + 215)
    )
    assert labels.unscorable_blocks == 0 and labels.blocks == 5 and labels.usable.all()
    assert list(labels.rises) == [changes[0], changes[2]]
    # Scored from 0.25 s after an aligned change, not 0.5 s after the prompt.
    targets = labels.window_targets(CFG)
    starts = np.arange(len(targets)) * CFG.hop
    first_fist = starts[targets == FIST][0]
    assert changes[0] + 50 <= first_fist < changes[0] + 60
    # Against the muscle, a detector that follows it exactly is right;
    # against the prompts it is not.
    ends = starts + CFG.window - 1
    follows = muscle[ends - 20]
    aligned = score_session("s", [seg], [follows], CFG, [labels])
    prompted = score_session("s", [seg], [follows], CFG)
    assert aligned.balanced_accuracy == 1.0 and aligned.false_activations == 0
    assert (
        prompted.balanced_accuracy < 0.98 and prompted.reaction_error_rate > 0.1
    )  # the windows 0.5-1 s late
    assert aligned.onset_latency_ms is not None and aligned.onset_latency_ms < 150
    # No squeeze in prompt block 3 (of 7): no crossing near its start or end, so neither it nor the
    # rest blocks it bounds (2 and 4) are scored.
    weak, weak_muscle = blocks_segment(muscle_lag_s=0.5, weak_block=3, blocks=7)
    weak_labels = session_labels([weak], "aligned")[0]
    assert (
        weak_labels.unscorable == {2, 3, 4}
        and weak_labels.unscorable_blocks == 3
        and weak_labels.blocks == 7
    )
    assert (
        not weak_labels.usable[2120:5100].any()
        and weak_labels.usable[:2100].all()
        and weak_labels.usable[5120:].all()
    )
    assert len(weak_labels.rises) == 2
    decided = weak_muscle[np.arange(len(weak_labels.window_targets(CFG))) * 10 + 79]
    score = score_session("w", [weak], [decided], CFG, [weak_labels])
    assert score.unscorable_blocks == 3 and score.blocks == 7 and score.balanced_accuracy == 1.0
    # A part (the within-session test part) keeps what it contains.
    part = weak_labels.part(2600)
    assert part.blocks == 5 and part.unscorable_blocks == 3 and len(part.rises) == 1
    # An envelope that hardly tells squeeze from rest places no change: scored by the prompts.
    faint = Segment(
        "faint", np.round(seg.emg * np.where(muscle, 0.03, 1.0)[:, None]).astype(np.int16), seg.grip
    )
    by_prompts = session_labels([faint], "aligned")[0]
    assert by_prompts.labelled_by == "prompts" and labels.labelled_by == "muscle"
    np.testing.assert_array_equal(by_prompts.grip, seg.grip)
    assert score_session("f", [faint], [follows], CFG, [by_prompts]).labelled_by == "prompts"


def test_false_activations_per_minute_at_rest():
    rest = Segment("0.txt", np.zeros((12000, 8), np.int16), np.zeros(12000, bool))  # one minute
    n = len(window_targets(rest, CFG))
    closed = np.zeros(n, bool)
    closed[100:110] = True  # one close, held 0.5 s
    closed[500:502] = True  # another
    score = score_session("r", [rest], [closed], CFG, session_labels([rest], "aligned"))
    assert score.false_activations == 2 and score.rest_minutes == pytest.approx(1.0)
    assert score.false_activations_per_min == pytest.approx(2.0)
    # In 7.txt a close just before the muscle's crossing is the squeeze's, not a false one.
    seg, muscle = blocks_segment(muscle_lag_s=0.0)
    ends = np.arange(len(window_targets(seg, CFG))) * CFG.hop + CFG.window - 1
    early = muscle[np.minimum(ends + 30, len(seg) - 1)]  # closes 0.15 s before the muscle
    assert (
        score_session("s", [seg], [early], CFG, session_labels([seg], "aligned")).false_activations
        == 0
    )


def test_bench_protocols_on_real_sessions():
    sessions = [load_session(session_dir(f"10000-{i}")) for i in (1, 2)]
    within = within_session(sessions, CONFIGS["paper"], "paper")
    assert [s.session for s in within.sessions(None)] == ["10000-1", "10000-2"]
    assert within.sessions("evaluation") == []  # 10000 is a development participant
    assert all(s.balanced_accuracy > 0.95 for s in within.sessions(None, "prompt"))
    cross = cross_session(sessions, CONFIGS["robust"], "robust")
    assert [s.session for s in cross.sessions("development")] == ["10000-2"]
    summary = cross.to_dict()
    keys = {
        "median_balanced_accuracy",
        "p10_balanced_accuracy",
        "median_false_close_rate",
        "median_onset_latency_ms",
        "p90_onset_latency_ms",
        "false_activations_per_min",
        "false_activations_per_min_p90",
        "unscorable_blocks",
        "skipped",
    }
    assert (
        keys <= set(summary) and keys <= set(summary["prompt_aligned"]) and summary["tested"] == 0
    )
    assert summary["by_split"]["development"]["tested"] == 1 and keys <= set(
        summary["by_split"]["development"]
    )
    assert set(summary["sessions"][0]) >= {
        "balanced_accuracy",
        "false_close_rate",
        "onset_latency_ms",
        "split",
        "prompt_aligned",
    }
    # Recalibrated: adapted on 10000-2's first two squeezes, tested on the rest of 10000-2.
    calibration, parts = recalibration_part(sessions[1])
    assert (
        calibration.grip.sum() > 0
        and calibration.grip[-1]
        and parts[0] == (0, len(sessions[1].segments[0]))
    )
    assert parts[1] == (len(calibration), len(sessions[1].segments[1]))
    assert 18.0 < calibration.duration_s < 22.0
    recalibrated = run_protocol("recalibrated", sessions, CONFIGS["robust"], "robust")
    assert [s.session for s in recalibrated.sessions(None)] == ["10000-2"]
    assert recalibrated.sessions(None)[0].balanced_accuracy > 0.9


def test_session_without_fist_in_calibration_is_skipped():
    rest = Segment("r", np.zeros((2000, 8), np.int16), np.zeros(2000, bool))
    late_fist = step_segment(rest_s=8.0, fist_s=2.0)  # the first 40 % holds no fist
    lonely = Session(session_dir("10000-1"), "p", "1", (rest, late_fist))
    result = within_session([lonely], CONFIGS["paper"], "paper")
    assert result.sessions(None) == []
    assert (
        result.skipped[0]["session"] == "p-1"
        and "no scored fist windows" in result.skipped[0]["reason"]
    )
    assert (
        cross_session([lonely], CONFIGS["paper"], "paper").skipped[0]["reason"]
        == "participant has a single session"
    )
    # The ceiling diagnostic fits on the test part (which has the fist) and scores that part.
    ceiling = run_protocol(CEILING, [lonely], CONFIGS["paper"], "paper")
    assert ceiling.protocol == CEILING and ceiling.skipped == []
    assert [s.session for s in ceiling.sessions(None, "prompt")] == ["p-1"]
    assert ceiling.sessions(None, "prompt")[0].balanced_accuracy == 1.0
    step = step_segment(rest_s=7.0, fist_s=3.0)
    early_fist = Segment(
        "f", step.emg[::-1].copy(), step.grip[::-1].copy()
    )  # fist only in the first 30 %
    early_fist = Session(session_dir("10000-1"), "p", "2", (rest, early_fist))
    assert (
        "test part"
        in run_protocol(CEILING, [early_fist], CONFIGS["paper"], "paper").skipped[0]["reason"]
    )
    # Recalibration needs two squeezes at the start of the new wearing.
    single = Session(session_dir("10000-1"), "p", "2", (rest, step))
    assert (
        "fewer than 2 squeezes"
        in run_protocol("recalibrated", [lonely, single], CONFIGS["paper"], "paper").skipped[0][
            "reason"
        ]
    )


def test_stream_matches_offline_decisions_and_switches_models():
    session = load_session(session_dir("10000-1"))
    seg = session.segments[1]
    model = train(list(session.segments), CONFIGS["robust"])
    offline = decide(model, seg)
    stream = GraspStream()
    stream.set_model(model)
    decisions = []
    for start in range(0, len(seg), 2):  # 2-sample frames, as the Myo sends them
        frame = seg.emg[start : start + 2].astype(np.float64)
        decisions += stream.push(frame, sample_times_ns(start + len(frame), len(frame), 1e9))
    np.testing.assert_array_equal([d.closed for d in decisions], offline)
    # source_ts_ns is the newest sample's stamp (here: its index + 1).
    assert [d.source_ts_ns for d in decisions[:2]] == [100, 110]
    paper = train(list(session.segments), CONFIGS["paper"])
    stream.set_model(paper)
    after = stream.push(seg.emg[:25].astype(np.float64), np.arange(25))
    assert len(after) == 2 and stream.model is paper  # decides on the buffered window at once
    assert max(d.decide_ns for d in decisions) > 0


def test_ring_buffer_keeps_newest_samples_in_order():
    buf = RingBuffer(5, 1)
    buf.push(np.arange(3.0)[:, None])
    buf.push(np.arange(3.0, 9.0)[:, None])
    np.testing.assert_array_equal(buf.latest(5)[:, 0], [4, 5, 6, 7, 8])
    with pytest.raises(ValueError):
        buf.latest(6)


def test_calibration_labelling():
    assert parse_plan("rest:2.5,fist:2.0") == [("rest", 2.5), ("fist", 2.0)]
    for bad in ("rest:2.5", "rest:x,fist:1", "relax:1,fist:1", "rest:-1,fist:1"):
        with pytest.raises(ValueError):
            parse_plan(bad)
    cal = StreamCalibrator(parse_plan("rest:1,fist:0.5"), 200.0)
    cal.push(np.ones((250, 8)))
    assert not cal.done
    cal.push(np.ones((100, 8)))
    seg = cal.segment()
    assert len(seg) == 300 and seg.grip.sum() == 100 and seg.since_change[0] > 100
    prompts = prompt_schedule(1_000_000_000, 1.0, 1.0, 2)
    ts = np.arange(0, 5_000_000_000, 5_000_000)  # 200 Hz from t = 0 to 5 s
    live = label_by_schedule(np.zeros((len(ts), 8)), ts, prompts, 200.0)
    assert len(live) == 800 and live.grip.sum() == 400
    assert live.since_change[0] == 0  # the first prompt counts as a change
