"""Paper eq. (3)-(4): pose increments of the arm between consecutive used samples.

    Δp_SW(t) = p_SW(t) − p_SW(t−1)            [m], Σ_S
    ΔQ_F(t)  = Q_F(t) ⊗ Q_F(t−1)^−1           (w, x, y, z), the rotation in Σ_S from t−1 to t

"t−1" is the previous *published* pose, so a dropped sample never loses displacement: the next
increment spans it. ΔQ_F is returned with w >= 0 (the short way round), which the downstream SVD
average (eq. 12-15) is indifferent to but a reader finds easier.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.quaternion import IDENTITY, canonical, conjugate, multiply, normalize
from schemas.messages import ArmIncrement


@dataclass(frozen=True)
class ArmIncrementValue:
    """One result of eq. (2)-(4) for the forearm sample at ``source_ts_ns``."""

    source_ts_ns: int
    delta_p_m: np.ndarray
    delta_q: np.ndarray
    wrist_position_m: np.ndarray  # p_SW(t)
    forearm_quaternion: np.ndarray  # Q_F(t)
    first: bool  # no previous pose (start, or after a calibration): delta is zero

    def message(self, session: str, seq: int) -> ArmIncrement:
        """This increment as the bus carries it: number ``seq`` of a chain numbered one by one
        (``prev_seq`` is the one before, -1 where the chain starts)."""
        return ArmIncrement(
            session=session,
            seq=seq,
            source_ts_ns=self.source_ts_ns,
            delta_p_m=tuple(self.delta_p_m),
            delta_q=tuple(self.delta_q),
            wrist_position_m=tuple(self.wrist_position_m),
            forearm_quaternion=tuple(self.forearm_quaternion),
            prev_seq=-1 if self.first else seq - 1,
        )

    def is_finite(self) -> bool:
        # one numpy call, not one per vector: this runs for every IMU pair
        return bool(
            np.isfinite(
                np.concatenate(
                    (self.delta_p_m, self.delta_q, self.wrist_position_m, self.forearm_quaternion)
                )
            ).all()
        )


class IncrementTracker:
    """Keeps the previous pose and turns each new pose into an increment."""

    def __init__(self) -> None:
        self._p_prev: np.ndarray | None = None
        self._q_prev: np.ndarray | None = None

    def reset(self) -> None:
        """Start a new chain: the next pose is a new reference (e.g. after recalibration)."""
        self._p_prev = self._q_prev = None

    def update(self, source_ts_ns: int, wrist_position_m, forearm_quaternion) -> ArmIncrementValue:
        p = np.asarray(wrist_position_m, dtype=float)
        q = canonical(normalize(forearm_quaternion))
        if self._p_prev is None:
            dp, dq, first = np.zeros(3), IDENTITY.copy(), True
        else:
            dp = p - self._p_prev
            dq = canonical(normalize(multiply(q, conjugate(self._q_prev))))
            first = False
        self._p_prev, self._q_prev = p, q
        return ArmIncrementValue(source_ts_ns, dp, dq, p, q, first)
