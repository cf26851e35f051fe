"""Quaternion helpers, (w, x, y, z) everywhere.

scipy's ``Rotation`` is the reference implementation; it is scalar-last by default, so the
conversion happens here, once. The small numpy functions exist for hot paths (1 kHz loops), where
constructing ``Rotation`` objects per call costs tens of microseconds; tests check them against
scipy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def to_rotation(q_wxyz) -> Rotation:
    return Rotation.from_quat(np.asarray(q_wxyz, dtype=float), scalar_first=True)


def from_rotation(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def hamilton(a, b) -> tuple[float, float, float, float]:
    """a ⊗ b on sequences of Python floats: the numpy-free form of ``multiply`` for 1 kHz loops
    (arithmetic on numpy scalars is several times slower)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b of (w, x, y, z) quaternions."""
    return np.array(
        hamilton(np.asarray(a, dtype=float).tolist(), np.asarray(b, dtype=float).tolist())
    )


def conjugate(q) -> np.ndarray:
    """Inverse of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)


def normalize(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q)


def canonical(q) -> np.ndarray:
    """The representative with w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    return -q if q[0] < 0 else q


def rotation_matrix(q) -> np.ndarray:
    """Paper eq. (1): rotation matrix of a unit quaternion {η, ε}."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def angle_between(a, b) -> float:
    """Rotation angle from a to b [rad]."""
    d = abs(float(np.dot(normalize(a), normalize(b))))
    return 2.0 * float(np.arccos(min(1.0, d)))


def svd_average(quaternions) -> np.ndarray:
    """Paper eq. (12)-(15): principal left singular vector of the 4×N matrix, normalised.

    The sign of a singular vector is arbitrary; we return the one with w >= 0.
    """
    m = np.asarray(quaternions, dtype=float).T  # 4 x N
    u, _, _ = np.linalg.svd(m, full_matrices=False)
    return canonical(u[:, 0] / np.linalg.norm(u[:, 0]))
