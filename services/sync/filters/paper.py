"""The paper's smoother, exactly: sliding averages of the last N increments,
applied by eq. (16)-(17).

    Δp_avg(t) = (1/N) Σ_{i=1..N} Δp_SW,i                               eq. (12)
    ΔQ_avg(t) = u_1 / |u_1|,  M = [ΔQ_F(t−N+1) … ΔQ_F(t)] = U Σ Vᵀ      eq. (13)-(15)
    p_R(t+1) = p_R(t) + Δp_avg(t),   Q_R(t+1) = ΔQ_avg(t) ⊗ Q_R(t)      eq. (16)-(17)

"t" counts increments, not control ticks: each new increment makes one averaged step, applied at
the next 1 kHz tick (the paper's stepping, since its data update rate is 50 Hz); without a new
increment the target holds ("Host 2 continues to use the previous data"). Increments that arrive
together (Bluetooth bunching) each make their own step, and the steps are applied together.

Exactly-once: each Δp_i lies in N consecutive windows with weight 1/N, so Σ_t Δp_avg(t) = Σ_i Δp_i
once N−1 further increments have pushed it out of the window. The window starts full of zero
increments (the arm at rest) for the same reason. The IMU keeps streaming (zero) increments while
the arm rests, so the flush happens by itself within N−1 samples (180 ms at 50 Hz); the robot
then has moved exactly ``scale`` times as far as the wrist. Only ``scale`` differs from the paper:
it multiplies Δp (the mapping human -> robot); rotations are not scaled.

A lost increment's Δp never reaches the sum, so it leaves a permanent offset (the absolute pose
that travels with each increment is ignored here, as in the paper; see BestFilter).
"""

from __future__ import annotations

import numpy as np

from common.quaternion import IDENTITY, multiply, normalize, svd_average
from schemas.messages import ArmIncrement
from services.sync.smoother import Pose, Smoother


class PaperFilter(Smoother):
    """Eq. (12)-(17) with window N (the paper's N = 10)."""

    def __init__(self, scale: float = 1.0, window: int = 10):
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.scale = float(scale)
        self.window = window

    def reset(self, p_r0, q_r0, reference: ArmIncrement) -> None:
        self._p = np.array(p_r0, dtype=float)
        self._q = normalize(q_r0)
        self._pose: Pose = (tuple(self._p.tolist()), tuple(self._q.tolist()))
        self._delta_p = np.zeros((self.window, 3))  # ring buffer of scale·Δp_SW [m]
        self._delta_q = np.tile(IDENTITY, (self.window, 1))  # ring buffer of ΔQ_F
        self._next = 0
        self._step_p = np.zeros(3)  # averaged steps not yet applied
        self._step_q = IDENTITY.copy()
        self._step_ts_ns = 0
        self._pending = False
        self.source_ts_ns = reference.source_ts_ns

    def add(self, increment: ArmIncrement) -> None:
        slot = self._next % self.window
        self._delta_p[slot] = self.scale * np.asarray(increment.delta_p_m)
        self._delta_q[slot] = increment.delta_q
        self._next += 1
        dp_avg = self._delta_p.mean(axis=0)  # eq. (12)
        dq_avg = svd_average(self._delta_q)  # eq. (13)-(15)
        self._step_p = self._step_p + dp_avg
        self._step_q = multiply(dq_avg, self._step_q)
        self._step_ts_ns = increment.source_ts_ns
        self._pending = True

    def tick(self, now_ns: int) -> Pose:
        if self._pending:
            self._p = self._p + self._step_p  # eq. (16)
            self._q = normalize(multiply(self._step_q, self._q))  # eq. (17)
            self._pose = (tuple(self._p.tolist()), tuple(self._q.tolist()))
            self._step_p = np.zeros(3)
            self._step_q = IDENTITY.copy()
            self.source_ts_ns = self._step_ts_ns
            self._pending = False
        return self._pose
