"""Tracking metrics beside the paper's S_RMSE / S_MAE: the delay the person feels,
orientation error.

- :func:`motion_delay_s`: the **motion-to-motion delay**, the lag that best aligns the robot's
  TCP velocity with the true wrist's (normalised cross-correlation of the 3-D velocity vectors,
  on a uniform grid): Bluetooth, pairing, filtering and the robot's following included.
- :func:`orientation_error_deg`: the angle between the TCP's rotation since the engage and the
  hand's (forearm's) since the engage, per sample [deg].
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

#: Resolution of the delay search [s].
DELAY_STEP_S = 0.002
#: Longest delay searched [s]; and the longest lead (a robot ahead of the wrist: negative delay).
MAX_DELAY_S = 0.4
MAX_LEAD_S = 0.1


def motion_delay_s(
    t_s: np.ndarray,
    human_m: np.ndarray,
    robot_m: np.ndarray,
    max_delay_s: float = MAX_DELAY_S,
    step_s: float = DELAY_STEP_S,
    max_lead_s: float = MAX_LEAD_S,
) -> float:
    """Lag d in [−max_lead, max_delay] maximising Σ v_H(t)·v_R(t + d) /
    (|v_H| |v_R|) over the overlap [s].

    ``t_s`` (n,) increasing sample times, ``human_m`` and ``robot_m`` (n, 3) positions at them.
    NaN if either path does not move or the record is shorter than twice the longest delay."""
    t_s = np.asarray(t_s, dtype=float)
    if len(t_s) < 4 or t_s[-1] - t_s[0] < 2 * (max_delay_s + max_lead_s):
        return float("nan")
    grid = np.arange(t_s[0], t_s[-1], step_s)
    v = [
        np.gradient(
            np.column_stack([np.interp(grid, t_s, p[:, i]) for i in range(3)]), step_s, axis=0
        )
        for p in (np.asarray(human_m), np.asarray(robot_m))
    ]
    vh, vr = v
    lead = int(round(max_lead_s / step_s))
    lags = np.arange(-lead, int(round(max_delay_s / step_s)) + 1)
    n = len(grid) - lags[-1] - lead
    a = vh[lead : lead + n]
    scores = []
    for k in lags:
        b = vr[lead + k : lead + k + n]
        denominator = np.sqrt(np.sum(a * a) * np.sum(b * b))
        scores.append(np.sum(a * b) / denominator if denominator > 0 else -np.inf)
    scores = np.asarray(scores)
    if not np.isfinite(scores).any():
        return float("nan")
    best = int(np.argmax(scores))
    if 0 < best < len(lags) - 1:  # parabolic refinement between grid steps
        y0, y1, y2 = scores[best - 1 : best + 2]
        curvature = y0 - 2 * y1 + y2
        offset = 0.5 * (y0 - y2) / curvature if curvature < 0 else 0.0
        return float((lags[best] + offset) * step_s)
    return float(lags[best] * step_s)


def orientation_error_deg(human_q: np.ndarray, robot_q: np.ndarray) -> np.ndarray:
    """Angle [deg] between Q_H(t) ⊗ Q_H(0)⁻¹ and Q_R(t) ⊗ Q_R(0)⁻¹ (rotations since the first
    sample, both in the base frame Σ_S = Σ_MB), per sample; (n, 4) w x y z each."""
    h = Rotation.from_quat(np.asarray(human_q), scalar_first=True)
    r = Rotation.from_quat(np.asarray(robot_q), scalar_first=True)
    return np.degrees(((r * r[0].inv()) * (h * h[0].inv()).inv()).magnitude())
