"""Inverse kinematics of the operator's arm: wrist position -> band orientations (inverse of eq. 2).

The elbow lies on the circle of points l_U from the shoulder and l_F from the wrist. We take the
point of that circle lowest in Σ_S (natural elbow-down swivel: the elbow hangs under the
shoulder-wrist line). The bands' frames then follow from the arm's geometry:

- upper arm: x along the humerus (shoulder -> elbow), y along the elbow's hinge axis (normal to
  the plane of the arm), z = x × y, the side away from the elbow's bend;
- forearm: x along the forearm (elbow -> wrist), y along the same hinge axis (the forearm rotates
  about the hinge only: no pronation or supination, the smooth rule chosen here), z = x × y.

In the reference pose (wrist straight ahead, (l_U + l_F, 0, 0)) both frames are Σ_S itself, so
Q_U = Q_F = identity with band z up, as the calibration expects. A wrist beyond the arm's reach is
projected onto it (the elbow cannot hyper-extend), so eq. (2) of the result gives the wrist
position actually reached.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from common.arm_model import ArmModel

_DOWN = np.array([0.0, 0.0, -1.0])
#: Elbow direction when the wrist is straight above or below the shoulder (swivel undefined).
_FALLBACK = np.array([0.0, -1.0, 0.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perpendicular(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Component of v normal to unit ``axis`` (both (n, 3)), not normalised."""
    return v - np.sum(v * axis, axis=-1, keepdims=True) * axis


def arm_orientations(arm: ArmModel, wrist_m) -> tuple[np.ndarray, np.ndarray]:
    """Q_U, Q_F ((n, 4), w x y z, w >= 0) placing the wrist at ``wrist_m``
    ((n, 3) or (3,), m, Σ_S)."""
    w = np.atleast_2d(np.asarray(wrist_m, dtype=float))
    a, b = arm.upper_arm_m, arm.forearm_m
    d = np.linalg.norm(w, axis=1, keepdims=True)
    if np.any(d < abs(a - b) + 1e-6):
        raise ValueError(f"wrist closer than {abs(a - b):.3f} m to the shoulder cannot be reached")
    u = w / d
    # Elbow swivel direction: "down", normal to the shoulder-wrist line.
    n = _perpendicular(np.broadcast_to(_DOWN, w.shape), u)
    degenerate = np.linalg.norm(n, axis=1) < 1e-6
    if np.any(degenerate):
        n[degenerate] = _perpendicular(
            np.broadcast_to(_FALLBACK, (int(degenerate.sum()), 3)), u[degenerate]
        )
    n = _unit(n)
    c = (a * a - b * b + d * d) / (2 * d)  # elbow's projection on the shoulder-wrist line
    r = np.sqrt(np.clip(a * a - c * c, 0.0, None))  # radius of the elbow circle
    elbow = c * u + r * n
    x_u = _unit(elbow)
    x_f = _unit(w - elbow)
    # Beyond reach (c > a, r = 0) the two segments align with u; the wrist reached is at l_U + l_F.
    z_u = -_unit(_perpendicular(n, x_u))
    y = np.cross(z_u, x_u)
    z_f = np.cross(x_f, y)
    r_u = np.stack([x_u, y, z_u], axis=2)  # columns are the band axes in Σ_S
    r_f = np.stack([x_f, y, z_f], axis=2)
    q_u = Rotation.from_matrix(r_u).as_quat(canonical=True, scalar_first=True)
    q_f = Rotation.from_matrix(r_f).as_quat(canonical=True, scalar_first=True)
    return q_u, q_f
