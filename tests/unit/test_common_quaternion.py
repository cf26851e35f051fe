"""Quaternion helpers against scipy's Rotation (the independent reference)."""

import numpy as np
from scipy.spatial.transform import Rotation

from common import quaternion as quat


def _random_quats(n, seed=0):
    return Rotation.random(n, random_state=seed).as_quat(scalar_first=True)


def test_eq1_rotation_matrix_matches_scipy():
    for q in _random_quats(50):
        np.testing.assert_allclose(
            quat.rotation_matrix(q),
            Rotation.from_quat(q, scalar_first=True).as_matrix(),
            atol=1e-12,
        )


def test_hamilton_product_and_conjugate_match_scipy():
    a, b = _random_quats(2, seed=1)
    expected = Rotation.from_quat(a, scalar_first=True) * Rotation.from_quat(b, scalar_first=True)
    np.testing.assert_allclose(
        quat.canonical(quat.multiply(a, b)),
        quat.canonical(expected.as_quat(scalar_first=True)),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        quat.canonical(quat.multiply(a, quat.conjugate(a))), quat.IDENTITY, atol=1e-12
    )


def test_eq12_15_svd_average_matches_scipy_mean_up_to_sign():
    rng = np.random.default_rng(2)
    centre = Rotation.random(random_state=3)
    spread = Rotation.from_rotvec(rng.normal(scale=0.1, size=(10, 3)))
    qs = (spread * centre).as_quat(scalar_first=True)
    qs[::3] *= -1  # q and -q are the same rotation; the SVD average must not care
    expected = quat.canonical(
        Rotation.from_quat(qs, scalar_first=True).mean().as_quat(scalar_first=True)
    )
    np.testing.assert_allclose(quat.svd_average(qs), expected, atol=1e-9)


def test_angle_between():
    a = quat.IDENTITY
    b = Rotation.from_euler("z", 30, degrees=True).as_quat(scalar_first=True)
    assert abs(np.degrees(quat.angle_between(a, b)) - 30.0) < 1e-9
