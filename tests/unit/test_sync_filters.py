"""The sync filters: the paper's eq. (12)-(17) exactly, exactly-once displacement, losses, holds."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.quaternion import angle_between, conjugate, from_rotation, multiply, to_rotation
from services.sync.filters import tangent
from services.sync.filters.best import BestFilter, BestParams
from services.sync.filters.kalman import KinematicGain
from services.sync.filters.paper import PaperFilter
from services.sync.smoother import make_smoother
from teleop.bench.filters import make_increments

T0 = 1_700_000_000_000_000_000
PERIOD = 20_000_000  # 50 Hz [ns]
LATENCY = 15_000_000  # sample to arrival [ns]
P_R0 = np.array([0.40, 0.10, 0.30])
Q_R0 = from_rotation(Rotation.from_euler("xyz", [170, 10, -30], degrees=True))


def random_walk(rng, n, step_m=0.004, step_deg=3.0):
    """Absolute arm poses p_SW (n, 3), Q_F (n, 4) with random steps, and their 50 Hz stamps."""
    p = np.array([0.3, -0.2, 0.1]) + np.cumsum(rng.normal(0, step_m, (n, 3)), axis=0)
    steps = Rotation.from_rotvec(rng.normal(0, np.radians(step_deg), (n, 3)))
    r = Rotation.from_quat([0.2, 0.1, 0.0, 0.97])
    q = []
    for k in range(n):
        r = steps[k] * r
        q.append(from_rotation(r))
    return p, np.array(q), T0 + PERIOD * np.arange(n)


def at_rest(p, q, stamps, n_rest):
    """The arm stops at its last pose; the IMU keeps streaming it."""
    p = np.vstack([p, np.repeat(p[-1:], n_rest, axis=0)])
    q = np.vstack([q, np.repeat(q[-1:], n_rest, axis=0)])
    return p, q, T0 + PERIOD * np.arange(len(p))


def drive(smoother, increments, latency_ns=LATENCY, tail_ns=500_000_000):
    """Engage on increments[0]; deliver the rest at source_ts + latency; tick at 1 kHz."""
    smoother.reset(P_R0, Q_R0, increments[0])
    todo = list(increments[1:])
    ticks = np.arange(
        increments[0].source_ts_ns, increments[-1].source_ts_ns + latency_ns + tail_ns, 1_000_000
    )
    out_p, out_q = [], []
    for now in ticks.tolist():
        while todo and todo[0].source_ts_ns + latency_ns <= now:
            smoother.add(todo.pop(0))
        p, q = smoother.tick(now)
        out_p.append(p)
        out_q.append(q)
    return ticks, np.array(out_p), np.array(out_q)


def rotation_gap(a, b) -> float:
    """Distance of two unit quaternions up to sign (≈ half the angle between them [rad]).

    Unlike an arccos of the dot product it resolves differences far below 1e-8."""
    a, b = np.asarray(a), np.asarray(b)
    return float(min(np.linalg.norm(a - b), np.linalg.norm(a + b)))


def expected_pose(p, q, scale):
    """Eq. (16)-(17) summed: where the target must end when every increment counted once."""
    return P_R0 + scale * (p[-1] - p[0]), multiply(multiply(q[-1], conjugate(q[0])), Q_R0)


def test_paper_filter_reproduces_eq_12_to_17():
    rng = np.random.default_rng(1)
    n_window = 10
    p, q, stamps = random_walk(rng, 26, step_deg=8.0)
    increments = make_increments(p, q, stamps)
    f = PaperFilter(scale=1.0, window=n_window)
    f.reset(P_R0, Q_R0, increments[0])
    # Independent computation: numpy mean (eq. 12), scipy's rotation mean (= the principal singular
    # vector of eq. 13-15 up to sign), the window starting with zero increments.
    window_p = [np.zeros(3)] * n_window
    window_q = [np.array([1.0, 0.0, 0.0, 0.0])] * n_window
    p_r, r_r = P_R0.copy(), to_rotation(Q_R0)
    for k, inc in enumerate(increments[1:]):
        f.add(inc)
        p_f, q_f = f.tick(inc.source_ts_ns)
        window_p = window_p[1:] + [np.array(inc.delta_p_m)]
        window_q = window_q[1:] + [np.array(inc.delta_q)]
        p_r = p_r + np.mean(window_p, axis=0)  # eq. (16)
        r_r = Rotation.from_quat(window_q, scalar_first=True).mean() * r_r  # eq. (17)
        np.testing.assert_allclose(
            p_f, p_r, atol=1e-12, err_msg=f"position after increment {k + 1}"
        )
        assert rotation_gap(q_f, from_rotation(r_r)) < 1e-12, f"orientation after increment {k + 1}"
        assert f.source_ts_ns == inc.source_ts_ns


def test_paper_steps_once_per_increment_and_holds_between():
    p, q, stamps = random_walk(np.random.default_rng(2), 6)
    increments = make_increments(p, q, stamps)
    ticks, out_p, out_q = drive(PaperFilter(), increments)
    moved = np.flatnonzero(np.any(np.diff(out_p, axis=0) != 0, axis=1))
    assert len(moved) == len(increments) - 1, "one step per increment, at one tick each"
    last = moved[-1] + 1
    assert np.all(out_p[last:] == out_p[last]) and np.all(out_q[last:] == out_q[last]), (
        "holds without increments"
    )


def test_bunched_increments_each_make_their_step():
    p, q, stamps = random_walk(np.random.default_rng(3), 15)
    increments = make_increments(p, q, stamps)
    one_by_one, bunched = PaperFilter(), PaperFilter()
    for f in (one_by_one, bunched):
        f.reset(P_R0, Q_R0, increments[0])
    for inc in increments[1:]:
        one_by_one.add(inc)
        one_by_one.tick(0)
    for k in range(1, len(increments), 3):  # three arrive between two ticks
        for inc in increments[k : k + 3]:
            bunched.add(inc)
        bunched.tick(0)
    np.testing.assert_allclose(bunched.tick(0)[0], one_by_one.tick(0)[0], atol=1e-12)
    assert rotation_gap(bunched.tick(0)[1], one_by_one.tick(0)[1]) < 1e-12


@pytest.mark.parametrize("name", ["paper", "best"])
def test_total_displacement_is_applied_exactly_once(name):
    scale = 1.5
    # 5 s of rest: at rest best averages over about a second, so it settles to < 1 µm in ~4 s.
    p, q, stamps = at_rest(*random_walk(np.random.default_rng(4), 40, step_deg=1.0), n_rest=250)
    _, out_p, out_q = drive(make_smoother(name, scale=scale), make_increments(p, q, stamps))
    p_end, q_end = expected_pose(p, q, scale)
    np.testing.assert_allclose(out_p[-1], p_end, atol=1e-12 if name == "paper" else 1e-6)
    # Positions add exactly; the SVD average of rotations is not additive, so the paper's product
    # of averaged ΔQ only approximates the product of the ΔQ (the error is second order).
    if name == "paper":
        assert angle_between(out_q[-1], q_end) < np.radians(0.2)
    else:
        assert rotation_gap(out_q[-1], q_end) < 1e-7


def test_paper_needs_the_rest_increments_to_flush_its_window():
    p, q, stamps = random_walk(np.random.default_rng(5), 30)
    _, out_p, _ = drive(PaperFilter(), make_increments(p, q, stamps))
    p_end, _ = expected_pose(p, q, 1.0)
    assert np.linalg.norm(out_p[-1] - p_end) > 1e-3, (
        "without N-1 rest increments the last steps are still missing"
    )


def test_a_lost_increment_offsets_paper_but_not_best():
    p, q, stamps = at_rest(*random_walk(np.random.default_rng(6), 40, step_deg=1.0), n_rest=200)
    full = make_increments(p, q, stamps)
    lost = (10, 25)
    received = [inc for k, inc in enumerate(full) if k not in lost]
    p_end, q_end = expected_pose(p, q, 1.0)
    _, best_p, best_q = drive(BestFilter(), received)
    np.testing.assert_allclose(best_p[-1], p_end, atol=1e-6)
    assert rotation_gap(best_q[-1], q_end) < 1e-7
    _, paper_p, _ = drive(PaperFilter(), received)
    missing = sum(np.array(full[k].delta_p_m) for k in lost)
    np.testing.assert_allclose(paper_p[-1], p_end - missing, atol=1e-12)
    assert np.linalg.norm(missing) > 1e-3


def constant_velocity(v_m_s, n):
    t = PERIOD * np.arange(n) / 1e9
    p = np.array([0.3, -0.2, 0.1]) + np.outer(t, v_m_s)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return p, q, T0 + PERIOD * np.arange(n)


@pytest.mark.parametrize("lead_s", [0.0, 0.015])
def test_best_compensates_the_transport_delay_and_moves_continuously(lead_s):
    v = np.array([0.0, 0.2, 0.0])  # m/s
    p, q, stamps = constant_velocity(v, 80)
    increments = make_increments(p, q, stamps)
    best = BestFilter(
        params=BestParams(robot_lead_s=lead_s, sensor_latency_s=0.0)
    )  # stamps are the sampling instants
    ticks, best_p, _ = drive(best, increments, latency_ns=30_000_000, tail_ns=0)
    truth = P_R0 + np.outer((ticks - T0) / 1e9 + lead_s, v)  # where the wrist is lead_s from now
    settled = (ticks - T0) > 800_000_000
    # A filter without prediction would lag v·30 ms = 6 mm; the Kalman's velocity is exact here.
    assert np.abs(best_p[settled] - truth[settled]).max() < 1e-6
    best_step = np.linalg.norm(np.diff(best_p[settled], axis=0), axis=1).max()
    _, paper_p, _ = drive(PaperFilter(), increments, latency_ns=30_000_000, tail_ns=0)
    paper_step = np.linalg.norm(np.diff(paper_p[settled], axis=0), axis=1).max()
    sample_step = np.linalg.norm(v) * PERIOD / 1e9  # 4 mm
    assert paper_step > 0.9 * sample_step, "the paper steps once per 50 Hz increment"
    assert best_step < 0.1 * sample_step, "best spreads each update over the 1 kHz ticks"


def test_best_spreads_a_sudden_jump_over_the_blend_time():
    jump = np.array([0.0, 0.0, 0.01])  # the wrist estimate jumps 1 cm between two samples
    p = np.array([0.3, -0.2, 0.1]) + np.outer(np.arange(230) >= 30, jump)  # 4 s after it to settle
    q = np.tile([1.0, 0.0, 0.0, 0.0], (230, 1))
    _, out_p, _ = drive(BestFilter(), make_increments(p, q, T0 + PERIOD * np.arange(230)))
    steps = np.linalg.norm(np.diff(out_p, axis=0), axis=1)
    assert np.linalg.norm(out_p[-1] - out_p[0] - jump) < 1e-6
    assert steps.max() < 0.25 * np.linalg.norm(jump), (
        "no single tick takes a large part of the jump"
    )


def test_best_prediction_is_bounded_and_holds_on_a_stale_stream():
    params = BestParams()
    v = np.array([0.3, 0.0, 0.0])
    p, q, stamps = constant_velocity(v, 40)  # the stream stops while the arm moves
    increments = make_increments(p, q, stamps)
    ticks, out_p, _ = drive(BestFilter(params=params), increments, tail_ns=1_000_000_000)
    last_arrival = increments[-1].source_ts_ns + LATENCY
    last_sample_target = P_R0 + (p[-1] - p[0])
    overshoot = np.linalg.norm(out_p[ticks >= last_arrival] - last_sample_target, axis=1).max()
    assert overshoot <= np.linalg.norm(v) * params.max_prediction_s + 1e-4
    stale = ticks > last_arrival + params.stale_s * 1e9
    assert np.all(out_p[stale] == out_p[stale][0]), "holds once the stream is stale"


def test_best_stays_finite_on_degenerate_timestamps():
    p, q, stamps = random_walk(np.random.default_rng(7), 30)
    stamps = stamps.copy()
    stamps[5:10] = stamps[5]  # equal source times
    stamps[12] = stamps[11] - 5 * PERIOD  # a timestamp going backwards
    stamps[20:] += 3_000_000_000  # a 3 s pause
    f = BestFilter()
    f.reset(P_R0, Q_R0, make_increments(p[:1], q[:1], stamps[:1])[0])
    for inc in make_increments(p, q, stamps)[1:]:
        f.add(inc)
        for dt in (0, 1_000_000, 7_000_000):
            pose = f.tick(inc.source_ts_ns + dt)
            assert np.all(np.isfinite(pose[0])) and np.all(np.isfinite(pose[1]))
            assert abs(np.linalg.norm(pose[1]) - 1.0) < 1e-9


def test_tangent_maps_match_scipy():
    rng = np.random.default_rng(8)
    for v in list(rng.normal(0, 1.0, (50, 3))) + [
        np.zeros(3),
        np.array([1e-12, 0, 0]),
        np.array([0, 3.1, 0]),
    ]:
        q = np.array(tangent.exp(v))
        assert rotation_gap(q, from_rotation(Rotation.from_rotvec(v))) < 1e-12
        expected = Rotation.from_quat(q, scalar_first=True).as_rotvec()
        np.testing.assert_allclose(tangent.log(q), expected, atol=1e-12)
        np.testing.assert_allclose(tangent.log(-q), tangent.log(q), atol=1e-12)
        np.testing.assert_allclose(multiply(q, tangent.inverse(q)), [1, 0, 0, 0], atol=1e-15)


def kinematic_model(dt, q, order):
    """F and Q of the constant-velocity (order 2) or constant-acceleration (order 3) model with
    a reference state appended, written out."""
    if order == 2:
        F = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        Q = q * np.array([[dt**3 / 3, dt**2 / 2, 0.0], [dt**2 / 2, dt, 0.0], [0.0, 0.0, 0.0]])
    else:
        F = np.array(
            [
                [1.0, dt, dt**2 / 2, 0.0],
                [0.0, 1.0, dt, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
        Q = q * np.array(
            [
                [dt**5 / 20, dt**4 / 8, dt**3 / 6, 0.0],
                [dt**4 / 8, dt**3 / 3, dt**2 / 2, 0.0],
                [dt**3 / 6, dt**2 / 2, dt, 0.0],
                [0.0, 0.0, 0.0, 0.0],
            ]
        )
    return F, Q


@pytest.mark.parametrize("initial_variances", [(0.25,), (0.25, 1.0)])
def test_kinematic_gain_matches_the_matrix_kalman_filter(initial_variances):
    """State (x, v[, a], x_ref): the reference is latched after three steps (a copy of x, fully
    correlated with it), then refined, then fixed; process noise changes from step to step."""
    r = 0.0015**2
    order = len(initial_variances) + 1
    gain = KinematicGain(r, initial_variances)
    P = np.diag([0.0, *initial_variances, 0.0])
    H = np.zeros((1, order + 1))
    H[0, 0] = 1.0
    steps = [
        (0.02, 0.3),
        (0.02, 1e-4),
        (0.001, 0.3),
        (0.06, 3e-3),
        (0.02, 1e-5),
        (0.5, 0.3),
        (0.02, 0.01),
    ]
    for k, (dt, q) in enumerate(steps):
        if k == 3:
            gain.latch()
            P[-1, :], P[:, -1] = P[0, :], P[:, 0]
        if k == 6:
            gain.fix_reference()
            P[-1, :-1], P[:-1, -1] = 0.0, 0.0
        F, Q = kinematic_model(dt, q, order)
        P = F @ P @ F.T + Q
        K = P @ H.T / (H @ P @ H.T + r)
        P = (np.eye(order + 1) - K @ H) @ P
        np.testing.assert_allclose(gain.step(dt, q), K.ravel(), rtol=1e-10, atol=1e-300)
        assert (K[-1, 0] == 0.0) == (k < 3 or k == 6)


def test_best_follows_a_constant_acceleration_without_lag():
    """The position model is constant acceleration: a uniformly accelerating wrist (a min-jerk
    stroke's start) is predicted without the lag a constant-velocity filter has there (about
    a·(τ_v·h + h²/2) for its velocity lag τ_v and prediction horizon h: mm at 0.5 m/s²)."""
    a = np.array([0.0, 0.5, -0.3])  # m/s²
    n = 100
    t = PERIOD * np.arange(n) / 1e9
    p = np.array([0.3, -0.2, 0.1]) + 0.5 * np.outer(t**2, a)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    params = BestParams(robot_lead_s=0.015, sensor_latency_s=0.0)
    ticks, out_p, _ = drive(
        BestFilter(params=params),
        make_increments(p, q, T0 + PERIOD * np.arange(n)),
        latency_ns=30_000_000,
        tail_ns=0,
    )
    ahead_s = (ticks - T0) / 1e9 + params.robot_lead_s
    truth = P_R0 + 0.5 * np.outer(ahead_s**2, a)  # where the wrist is lead_s from now
    settled = (ticks - T0) > 1_000_000_000
    assert np.abs(out_p[settled] - truth[settled]).max() < 2e-5


def noisy_rest_then_stroke(rng, noise_m, n_before, n_after, stroke_m=np.array([0.0, 0.1, 0.05])):
    """Noisy samples of a still arm, the engage after ``n_before`` of them, ``n_after`` more still,
    then a 1 s minimum-jerk stroke and rest; returns the true p_SW, the measured increments and
    the index of the engage's reference sample."""
    n = n_before + n_after + 150
    tau = np.clip((np.arange(n) - (n_before + n_after)) / 50, 0.0, 1.0)
    true_p = np.array([0.3, -0.2, 0.1]) + np.outer(tau**3 * (10 - 15 * tau + 6 * tau**2), stroke_m)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    measured = true_p + rng.normal(0.0, noise_m, (n, 3))
    return true_p, make_increments(measured, q, T0 + PERIOD * np.arange(n)), n_before - 1


def test_best_filters_the_engage_reference():
    """The reference is an estimate of the engage pose from the samples before and after it, not
    the one noisy sample at the engage, which would stay as an offset of the whole stroke."""
    noise = 0.0015
    errors, single = [], []
    for seed in range(20):
        true_p, incs, ref = noisy_rest_then_stroke(np.random.default_rng(seed), noise, 40, 25)
        f = BestFilter()
        for inc in incs[: ref + 1]:
            f.track(inc)
        f.reset(P_R0, Q_R0, incs[ref])
        for inc in incs[ref + 1 :]:
            f.add(inc)
            f.tick(inc.source_ts_ns + LATENCY)
        errors.append(f.reference_position_m - true_p[ref])
        single.append(np.array(incs[ref].wrist_position_m) - true_p[ref])
    error_rms, single_rms = np.sqrt(np.mean(np.square(errors))), np.sqrt(np.mean(np.square(single)))
    assert single_rms > 0.8 * noise  # what latching the newest sample would leave
    assert error_rms < 0.35 * noise


def test_best_reference_is_fixed_after_reference_s():
    """Once the reference is fixed, the displacement counts exactly once relative to it."""
    _, incs, ref = noisy_rest_then_stroke(np.random.default_rng(1), 0.0015, 40, 60)
    f = BestFilter()
    for inc in incs[: ref + 1]:
        f.track(inc)
    f.reset(P_R0, Q_R0, incs[ref])
    references = []
    for inc in incs[ref + 1 :]:
        f.add(inc)
        references.append(f.reference_position_m.copy())
    fixed_from = int(BestParams().reference_s / (PERIOD / 1e9)) + 1
    assert np.linalg.norm(references[fixed_from - 5] - references[0]) > 1e-6  # refined at first
    assert all(np.array_equal(r, references[fixed_from]) for r in references[fixed_from:])
