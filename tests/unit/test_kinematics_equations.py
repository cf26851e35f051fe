"""Paper eq. (1)-(4) as the kinematics service computes them,
against scipy and hand-worked cases."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel
from common.increments import IncrementTracker
from common.quaternion import IDENTITY, angle_between

ARM = ArmModel(0.30, 0.25)


def _q(rotation: Rotation) -> np.ndarray:
    return rotation.as_quat(scalar_first=True)


def test_eq1_eq2_wrist_position_matches_scipy_rotation():
    """Eq. (1) inside eq. (2), against scipy applying each rotation to the segment vectors."""
    rotations = Rotation.random(40, random_state=7)
    for r_u, r_f in zip(rotations[:20], rotations[20:]):
        expected = r_u.apply([0.30, 0.0, 0.0]) + r_f.apply([0.25, 0.0, 0.0])
        np.testing.assert_allclose(ARM.wrist_position(_q(r_u), _q(r_f)), expected, atol=1e-12)


@pytest.mark.parametrize(
    "q_u, q_f, wrist",
    [
        # Reference pose: both segments straight forward.
        (IDENTITY, IDENTITY, (0.55, 0.0, 0.0)),
        # Upper arm forward, elbow at 90°, forearm pointing up (-90° about y turns x into +z).
        (IDENTITY, _q(Rotation.from_euler("y", -90, degrees=True)), (0.30, 0.0, 0.25)),
        # Upper arm hanging down, elbow at 90°, forearm forward.
        (_q(Rotation.from_euler("y", 90, degrees=True)), IDENTITY, (0.25, 0.0, -0.30)),
        # Upper arm to the left (+90° about z), forearm forward: an L in the horizontal plane.
        (_q(Rotation.from_euler("z", 90, degrees=True)), IDENTITY, (0.25, 0.30, 0.0)),
        # A band's roll about its own x axis does not move the wrist.
        (
            _q(Rotation.from_euler("x", 70, degrees=True)),
            _q(Rotation.from_euler("x", -40, degrees=True)),
            (0.55, 0, 0),
        ),
    ],
)
def test_eq2_hand_worked_cases(q_u, q_f, wrist):
    np.testing.assert_allclose(ARM.wrist_position(q_u, q_f), wrist, atol=1e-12)


def test_eq3_eq4_increments_hand_worked():
    tracker = IncrementTracker()
    first = tracker.update(0, (0.55, 0.0, 0.0), IDENTITY)
    assert first.first and np.allclose(first.delta_p_m, 0) and np.allclose(first.delta_q, IDENTITY)

    # Elbow from straight to 90° (forearm pointing up): the wrist moves by (-0.25, 0, +0.25).
    q_up = _q(Rotation.from_euler("y", -90, degrees=True))
    second = tracker.update(1, (0.30, 0.0, 0.25), q_up)
    assert not second.first
    np.testing.assert_allclose(second.delta_p_m, (-0.25, 0.0, 0.25), atol=1e-12)
    # ΔQ_F = Q_F(t) ⊗ Q_F(t-1)^-1 = the -90° rotation about y itself.
    np.testing.assert_allclose(second.delta_q, q_up, atol=1e-12)

    # A further 30° about z (in Σ_S, applied on the left): ΔQ_F is that rotation.
    q_next = _q(
        Rotation.from_euler("z", 30, degrees=True) * Rotation.from_euler("y", -90, degrees=True)
    )
    third = tracker.update(2, (0.30, 0.0, 0.25), q_next)
    np.testing.assert_allclose(
        third.delta_q, _q(Rotation.from_euler("z", 30, degrees=True)), atol=1e-12
    )
    np.testing.assert_allclose(third.delta_p_m, 0.0, atol=1e-15)


def test_increments_compose_back_to_the_pose():
    """Σ Δp = p(end) - p(start) and Π ΔQ ⊗ Q(start) = Q(end), whatever the path
    (eq. 16-17 inverse)."""
    rng = np.random.default_rng(3)
    tracker = IncrementTracker()
    rotations = Rotation.random(30, random_state=4)
    positions = rng.normal(size=(30, 3)) * 0.1
    incs = [tracker.update(i, p, _q(r)) for i, (p, r) in enumerate(zip(positions, rotations))]
    np.testing.assert_allclose(
        np.sum([i.delta_p_m for i in incs], axis=0), positions[-1] - positions[0], atol=1e-12
    )
    q = Rotation.from_quat(incs[0].forearm_quaternion, scalar_first=True)
    for inc in incs[1:]:
        assert inc.delta_q[0] >= 0  # the short way round
        q = Rotation.from_quat(inc.delta_q, scalar_first=True) * q
    assert angle_between(_q(q), _q(rotations[-1])) < 1e-9


def test_reset_starts_a_new_chain():
    tracker = IncrementTracker()
    tracker.update(0, (0.5, 0, 0), IDENTITY)
    tracker.reset()
    inc = tracker.update(1, (0.4, 0.1, 0), IDENTITY)
    assert inc.first and np.allclose(inc.delta_p_m, 0)


def test_arm_model_rejects_impossible_lengths():
    with pytest.raises(ValueError):
        ArmModel(0.0, 0.25)
    with pytest.raises(ValueError):
        ArmModel(0.3, float("nan"))
