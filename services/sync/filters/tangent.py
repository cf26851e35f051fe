"""Unit quaternion <-> rotation vector (the exp/log maps of SO(3)), (w, x, y, z).

Plain floats in and tuples out, for the 1 kHz path: scipy's ``Rotation.from_rotvec``/``as_rotvec``
and numpy's small-array arithmetic cost several microseconds per call there; tests check these
against scipy.
"""

from __future__ import annotations

import math

#: Below this angle [rad] sin(θ/2)/θ is replaced by its limit 1/2 (relative error < 1e-17).
_SMALL_ANGLE = 1e-9


def exp(rotvec) -> tuple[float, float, float, float]:
    """Quaternion of the rotation by |v| [rad] about v/|v|."""
    x, y, z = float(rotvec[0]), float(rotvec[1]), float(rotvec[2])
    angle = math.sqrt(x * x + y * y + z * z)
    s = 0.5 if angle < _SMALL_ANGLE else math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), x * s, y * s, z * s)


def log(q) -> tuple[float, float, float]:
    """Rotation vector [rad] of a unit quaternion, the short way round (angle <= π)."""
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    if w < 0.0:  # q and -q are the same rotation; -q is the one with angle <= π
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    k = 2.0 if n < _SMALL_ANGLE else 2.0 * math.atan2(n, w) / n
    return (x * k, y * k, z * k)


def inverse(q) -> tuple[float, float, float, float]:
    """Inverse of a unit quaternion (its conjugate)."""
    return (q[0], -q[1], -q[2], -q[3])
