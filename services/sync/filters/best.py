"""Our smoother: the absolute arm pose, a constant-velocity Kalman filter, and delay compensation.

Differences from the paper's filter, each measured with ``python -m services.sync.benchmark``:

1. Absolute pose instead of summed increments. Every increment carries p_SW(t) and Q_F(t), so
   since engaging (reference sample 0)

       p_R = p_R0 + scale·(p_SW(t) − p_SW(0)),    Q_R = (Q_F(t) ⊗ Q_F(0)⁻¹) ⊗ Q_R0

   which is eq. (16)-(17) summed in closed form. A lost or late increment leaves no offset: the
   next one carries the whole pose.
2. A constant-velocity Kalman filter on that pose, stepped with the true sample spacing from the
   source timestamps (so bunched, late and missing samples are weighted correctly). Position
   lives in R³; orientation in the tangent space of the current estimate (innovation
   log(z ⊗ r̂⁻¹), a rotation vector). It removes sensor jitter and, unlike a moving average, has
   no lag on a constant-velocity motion. It estimates the velocity needed by step 3. (A One Euro
   filter, Casiez 2012, with mincutoff/β tuned for these motions, gave 5-15 % more error: the
   velocity it predicts with is a low-passed derivative, which lags.)
3. Delay compensation: the estimate at the sample time is predicted forward to *now* by
   v·h, h = now − source_ts, bounded by ``max_prediction_s`` (with a skewed clock, h is clipped
   into [0, max_prediction_s]). This removes most of the transport delay and the 20 ms sample hold.
4. No 50 Hz steps: when a new estimate shows up, the jump between the previous output and the
   new prediction is spread linearly over ``blend_s`` of control ticks, so the 1 kHz target is
   continuous.
5. Stale stream: if no new sample has arrived for ``stale_s`` (by local arrival time, immune to
   clock skew), the target holds; after such a gap the filter restarts at the next measurement
   instead of predicting across the gap.

Exactly-once: the filter's fixed point is the measured pose, so while the arm rests (the IMU
keeps streaming) the target converges to p_R0 + scale·(p_SW − p_SW(0)); the tests check it to
< 1 µm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from common.quaternion import IDENTITY, conjugate, hamilton, multiply, normalize
from schemas.messages import ArmIncrement
from services.sync.filters import tangent
from services.sync.filters.cv_kalman import ConstantVelocityGain
from services.sync.smoother import Pose, Smoother


@dataclass(frozen=True)
class BestParams:
    """Tuning of BestFilter; defaults from the benchmark's sensor model (see benchmark.py)."""

    #: White-acceleration noise density of the wrist position [m²/s³] (higher: follows faster
    #: motion with less lag, passes more jitter).
    position_process_noise: float = 0.3
    #: Standard deviation of p_SW samples [m] (IMU orientation noise × arm length).
    position_noise_m: float = 0.0015
    #: Prior standard deviation of the wrist speed at engage [m/s].
    initial_speed_m_s: float = 0.5
    #: White angular-acceleration noise density of the forearm orientation [rad²/s³].
    orientation_process_noise: float = 3.0
    #: Standard deviation of Q_F samples, as a rotation angle [rad] (0.5°).
    orientation_noise_rad: float = 0.0087
    #: Prior standard deviation of the forearm's angular speed at engage [rad/s].
    initial_angular_speed_rad_s: float = 2.0
    #: Longest forward prediction from the newest sample's source time [s].
    max_prediction_s: float = 0.05
    #: Time over which a new estimate's jump is spread over the control ticks [s].
    blend_s: float = 0.02
    #: No new sample for this long (local arrival time) [s]: hold, and restart the filter.
    stale_s: float = 0.1
    #: Smallest sample spacing used (equal or reversed source timestamps) [s].
    min_sample_dt_s: float = 0.001


class BestFilter(Smoother):
    """Absolute pose + constant-velocity Kalman + bounded prediction + continuous blending."""

    def __init__(self, scale: float = 1.0, params: BestParams = BestParams()):
        self.scale = float(scale)
        self.params = params
        self._pos_gain = ConstantVelocityGain(
            params.position_process_noise, params.position_noise_m**2, params.initial_speed_m_s**2)
        self._rot_gain = ConstantVelocityGain(
            params.orientation_process_noise, params.orientation_noise_rad**2,
            params.initial_angular_speed_rad_s**2)
        self._max_prediction_ns = int(params.max_prediction_s * 1e9)
        self._blend_ns = int(params.blend_s * 1e9)
        self._stale_ns = int(params.stale_s * 1e9)
        self._min_dt_ns = int(params.min_sample_dt_s * 1e9)

    def reset(self, p_r0, q_r0, reference: ArmIncrement) -> None:
        self._p_r0 = np.array(p_r0, dtype=float)
        self._q_r0 = normalize(q_r0)
        self._p_sw0 = np.asarray(reference.wrist_position_m, dtype=float)
        self._q_f0_inv = conjugate(reference.forearm_quaternion)
        self._restart(reference.source_ts_ns, np.zeros(3), IDENTITY.copy())
        self._shown, self._next = self._next, None
        self.source_ts_ns = reference.source_ts_ns
        self._out: Pose = (self._shown.p, self._shown.q)  # the pose the last tick returned
        self._arrival_ns: int | None = None  # the tick that first showed self._shown
        self._blend_p = (0.0, 0.0, 0.0)  # [m]
        self._blend_r = (0.0, 0.0, 0.0)  # rotation vector [rad], Σ_MB

    def _restart(self, t_ns: int, x: np.ndarray, r: np.ndarray) -> None:
        """Estimate = this measurement, velocities unknown (engage, or after a stale gap)."""
        self._t_ns = t_ns
        self._x, self._v = x, np.zeros(3)  # displacement since engage [m], velocity [m/s]
        self._r, self._w = r, np.zeros(3)  # rotation since engage, angular velocity [rad/s]
        self._pos_gain.reset()
        self._rot_gain.reset()
        self._stage()

    def _stage(self) -> None:
        """Hand the estimate to the next tick as a target pose (p_R0 + x, r ⊗ Q_R0), in floats."""
        self._next = _Estimate(self._t_ns, tuple((self._p_r0 + self._x).tolist()),
                               tuple(normalize(multiply(self._r, self._q_r0)).tolist()),
                               tuple(self._v.tolist()), tuple(self._w.tolist()))

    def add(self, increment: ArmIncrement) -> None:
        z_p = self.scale * (np.asarray(increment.wrist_position_m) - self._p_sw0)
        z_r = multiply(increment.forearm_quaternion, self._q_f0_inv)
        t_ns = max(increment.source_ts_ns, self._t_ns + self._min_dt_ns)
        if t_ns - self._t_ns > self._stale_ns:
            self._restart(t_ns, z_p, z_r)
        else:
            dt = (t_ns - self._t_ns) / 1e9
            kx, kv = self._pos_gain.step(dt)
            x_pred = self._x + self._v * dt
            innovation = z_p - x_pred
            self._x = x_pred + kx * innovation
            self._v = self._v + kv * innovation
            kx, kv = self._rot_gain.step(dt)
            r_pred = multiply(tangent.exp(self._w * dt), self._r)
            innovation = np.array(tangent.log(multiply(z_r, conjugate(r_pred))))
            self._r = normalize(multiply(tangent.exp(kx * innovation), r_pred))
            self._w = self._w + kv * innovation
            self._t_ns = t_ns
            self._stage()
        self._sample_ts_ns = increment.source_ts_ns

    # The ticks use plain floats: numpy's per-call overhead dominates on 3- and 4-vectors.
    def _render(self, now_ns: int) -> Pose:
        """The shown estimate carried to now (at most max_prediction_s ahead), plus the blend."""
        e = self._shown
        h = min(max(now_ns - e.t_ns, 0), self._max_prediction_ns) / 1e9
        (px, py, pz), (vx, vy, vz), (wx, wy, wz) = e.p, e.v, e.w
        p = (px + vx * h, py + vy * h, pz + vz * h)
        q = hamilton(tangent.exp((wx * h, wy * h, wz * h)), e.q)
        since = now_ns - self._arrival_ns
        if since < self._blend_ns:
            k = 1.0 - since / self._blend_ns
            (bx, by, bz), (rx, ry, rz) = self._blend_p, self._blend_r
            p = (p[0] + k * bx, p[1] + k * by, p[2] + k * bz)
            q = hamilton(tangent.exp((k * rx, k * ry, k * rz)), q)
        return p, q

    def _stale(self, now_ns: int) -> bool:
        return self._arrival_ns is None or now_ns - self._arrival_ns > self._stale_ns

    def tick(self, now_ns: int) -> Pose:
        if self._next is not None:
            # Continuity: the blend starts where the previous estimate's curve is now and decays
            # onto the new estimate's curve.
            (ox, oy, oz), old_q = self._out if self._stale(now_ns) else self._render(now_ns)
            self._shown, self._next = self._next, None
            self._arrival_ns = now_ns
            self._blend_p = self._blend_r = (0.0, 0.0, 0.0)
            (px, py, pz), q = self._render(now_ns)
            self._blend_p = (ox - px, oy - py, oz - pz)
            self._blend_r = tangent.log(hamilton(old_q, tangent.inverse(q)))
            self.source_ts_ns = self._sample_ts_ns
        elif self._stale(now_ns):
            return self._out  # nothing new since engage, or the stream is stale: hold
        self._out = self._render(now_ns)
        return self._out


class _Estimate(NamedTuple):
    """What the ticks render: the filtered target pose at sample time t_ns and its rates."""

    t_ns: int
    p: tuple[float, float, float]  # [m], Σ_MB
    q: tuple[float, float, float, float]
    v: tuple[float, float, float]  # [m/s]
    w: tuple[float, float, float]  # [rad/s], Σ_MB
