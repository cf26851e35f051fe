"""The compiled IK step (services/robot/dls_kernel.py) against Pinocchio and LAPACK."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from common import panda
from schemas.messages import RobotStatus
from services.robot import dls_kernel as kernel
from services.robot.ik import DlsIk, revolute_chain
from services.robot.params import CONTROL_PERIOD_S, RobotParams

WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module")
def arm():
    return panda.load_pinocchio_arm()


def random_configurations(arm, n, seed=3):
    return np.random.default_rng(seed).uniform(
        arm.lowerPositionLimit, arm.upperPositionLimit, (n, 7)
    )


def test_the_chain_kinematics_are_pinocchios(arm):
    data, tcp = arm.createData(), arm.getFrameId(panda.TCP_FRAME)
    ik = DlsIk(arm, RobotParams())
    for q in random_configurations(arm, 200):
        ik.update_kinematics(q)
        pin.computeJointJacobians(arm, data, q)
        pin.updateFramePlacement(arm, data, tcp)
        np.testing.assert_allclose(ik.J, pin.getFrameJacobian(arm, data, tcp, WORLD), atol=1e-12)
        np.testing.assert_allclose(ik.tcp_position, data.oMf[tcp].translation, atol=1e-12)
        np.testing.assert_allclose(ik.tcp_rotation, data.oMf[tcp].rotation, atol=1e-12)


def test_jacobi_gives_the_singular_values_and_an_orthonormal_basis_from_any_start(arm):
    ik = DlsIk(arm, RobotParams())
    rng = np.random.default_rng(5)
    for q in random_configurations(arm, 50):
        J = ik.jacobian(q)
        for start in (
            np.eye(7),
            np.linalg.qr(rng.normal(size=(7, 7)))[0],
        ):  # identity or any orthogonal guess
            V = start.copy()
            sigma_sq = kernel.symmetric_eigen(J.T @ J, V)
            s = np.linalg.svd(J, compute_uv=False)
            np.testing.assert_allclose(
                np.sqrt(np.maximum(sigma_sq[:6], 0)), s, rtol=1e-9, atol=1e-12
            )
            assert abs(sigma_sq[6]) < 1e-12  # the null space of the 6×7 Jacobian
            np.testing.assert_allclose(V.T @ V, np.eye(7), atol=1e-12)
            np.testing.assert_allclose(V.T @ (J.T @ J) @ V, np.diag(sigma_sq), atol=1e-12)
            np.testing.assert_allclose(J @ V[:, 6], 0.0, atol=1e-12)


def test_the_condition_number_is_lapacks_and_infinite_at_a_singularity(arm):
    ik = DlsIk(arm, RobotParams())
    for q in random_configurations(arm, 50):
        J = ik.jacobian(q)
        assert kernel.condition_number(J, np.eye(7)) == pytest.approx(np.linalg.cond(J), rel=1e-6)
    J = ik.jacobian(panda.HOME_Q)
    J[:, 1:] = J[:, :1]  # rank 1
    assert kernel.condition_number(J, np.eye(7)) == np.inf


def test_the_cholesky_solve_is_lapacks():
    rng = np.random.default_rng(2)
    for _ in range(20):
        M = rng.normal(size=(6, 7))
        A, b = M @ M.T + 0.0025 * np.eye(6), rng.normal(size=6)
        np.testing.assert_allclose(
            kernel.solve_spd(A, b), np.linalg.solve(A, b), rtol=1e-10, atol=1e-12
        )


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-3, 1.0, 3.0, np.pi - 1e-7, np.pi])
def test_the_rotation_log_is_pinocchios_near_zero_and_pi_too(angle):
    rng = np.random.default_rng(int(angle * 1e3))
    out = np.empty(3)
    for _ in range(20):
        axis = rng.normal(size=3)
        R = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
        kernel.rotation_log(R, out)
        expected = pin.log3(R)
        if angle > np.pi - 1e-6:  # ±π are the same rotation
            assert np.linalg.norm(out) == pytest.approx(np.linalg.norm(expected), abs=1e-6)
            np.testing.assert_allclose(Rotation.from_rotvec(out).as_matrix(), R, atol=1e-6)
        else:
            np.testing.assert_allclose(out, expected, atol=1e-12)


def test_a_free_step_is_the_damped_least_squares_step_with_the_posture_in_the_null_space(arm):
    """Far from every limit (and small enough for the joint acceleration limit from rest), the step
    is exactly V diag(σ / (σ² + λ²)) Uᵀ·task plus the null-space pull (from LAPACK's SVD),
    and the kinematics left behind are those of the new command."""
    params = RobotParams()
    ik = DlsIk(arm, params)
    q = panda.HOME_Q + 0.05
    ik.update_kinematics(q)
    J = ik.J.copy()
    pose = ik.tcp_pose(q)
    target_position = pose.translation + [2e-6, -1e-6, 1e-6]
    target_rotation = pin.exp3(np.array([1e-6, 0.0, -2e-6])) @ pose.rotation
    twist = np.array([0.001, 0.0, 0.0, 0.0, 0.002, 0.0])
    step = ik.step(q, target_position, target_rotation, twist, kinematics_of_q=True)
    assert not step.limited

    error = np.concatenate(
        [target_position - pose.translation, pin.log3(target_rotation @ pose.rotation.T)]
    )
    task = params.ik_gain_per_s * CONTROL_PERIOD_S * error + CONTROL_PERIOD_S * twist
    U, s, Vt = np.linalg.svd(J)
    null = Vt[6]
    expected = (Vt[:6].T * (s / (s**2 + params.ik_damping**2))) @ U.T @ task
    expected += null * (params.posture_gain_per_s * CONTROL_PERIOD_S * null @ (ik.q_home - q))
    np.testing.assert_allclose(step.q - q, expected, atol=1e-13)
    assert step.condition == pytest.approx(s[0] / s[-1], rel=1e-9)
    assert step.position_error_m == pytest.approx(np.linalg.norm(error[:3]))
    np.testing.assert_allclose(ik.J, ik.jacobian(step.q), atol=0)  # kinematics of the result
    np.testing.assert_allclose(ik.tcp_position, ik.tcp_pose(step.q).translation, atol=1e-12)


def test_the_step_accepts_row_and_column_major_and_strided_arrays_alike(arm):
    ik = DlsIk(arm, RobotParams())
    pose = ik.tcp_pose(panda.HOME_Q)
    position = pose.translation + 0.01
    strided = np.zeros((6, 6))
    strided[::2, ::2] = pose.rotation
    results = []
    for rotation in (
        np.ascontiguousarray(pose.rotation),
        np.asfortranarray(pose.rotation),
        strided[::2, ::2],
    ):
        np.testing.assert_array_equal(rotation, pose.rotation)
        ik.stop()
        results.append(ik.step(panda.HOME_Q.copy(), position, rotation).q)
    for q in results[1:]:
        np.testing.assert_array_equal(q, results[0])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_target_leaves_the_command_where_it_is(arm, bad):
    ik = DlsIk(arm, RobotParams())
    pose = ik.tcp_pose(panda.HOME_Q)
    position = pose.translation.copy()
    position[1] = bad
    step = ik.step(panda.HOME_Q.copy(), position, pose.rotation)
    np.testing.assert_array_equal(step.q, panda.HOME_Q)
    assert step.status is RobotStatus.INVALID_TARGET and step.limited
    assert np.isfinite(ik.J).all()
    next_step = ik.step(
        step.q, pose.translation + [0.0, 0.001, 0.0], pose.rotation
    )  # and it recovers
    assert next_step.status is RobotStatus.OK and np.isfinite(next_step.q).all()


def test_only_a_serial_chain_of_seven_revolute_joints_is_taken(arm):
    with pytest.raises(ValueError, match="7 joints"):
        revolute_chain(panda.load_pinocchio(), panda.TCP_FRAME)  # 9: the fingers too
    locked = pin.buildReducedModel(arm, [7], panda.HOME_Q)  # joint 7 locked: 6 joints
    with pytest.raises(ValueError, match="7 joints"):
        revolute_chain(locked, panda.TCP_FRAME)
    full = panda.load_pinocchio()
    one_finger = pin.buildReducedModel(full, [7, 9], pin.neutral(full))  # 6 revolute + 1 prismatic
    with pytest.raises(ValueError, match="revolute-z"):
        revolute_chain(one_finger, panda.TCP_FRAME)
