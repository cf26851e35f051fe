"""Our smoother: the absolute arm pose, filtered before and after engaging, with delay compensation.

Differences from the paper's filter, measured with ``teleop bench tracking`` (and offline, through
the same Synchroniser, with ``python -m teleop.bench.filters``):

1. Absolute pose instead of summed increments. Every increment carries p_SW(t) and Q_F(t), so

       p_R = p_R0 + scale·(p̂_SW(t) − p̂_SW,ref),    Q_R = (Q̂_F(t) ⊗ Q̂_F,ref⁻¹) ⊗ Q_R0

   which is eq. (16)-(17) summed in closed form (hats: filtered). A lost or late increment leaves
   no offset: the next one carries the whole pose.
2. A Kalman filter on that pose, stepped with the true sample spacing from the source timestamps
   (so bunched, late and missing samples are weighted correctly). Position lives in R³ with a
   constant-acceleration model (x, v, a; white jerk); orientation in the tangent space of the
   current estimate (innovation log(z ⊗ r̂⁻¹), a rotation vector) with a constant-velocity model.
   The process noise follows the motion: ``rest_*`` while the arm is still, rising with the
   square of the estimated speed to ``moving_*`` at ``moving_speed_*``. At rest it averages over
   about a second (the wrist position scatters ~1.5 mm per sample from 0.3° of band noise), so
   the target neither jitters nor spikes when the prediction of step 4 multiplies a noisy
   velocity; in motion it follows with about 0.15 s of effective memory. (The rest noise is the
   highest that costs the shapes nothing: a movement starting from rest is picked up no later
   than by the old constant-velocity filter.)
   Why constant acceleration for the position: the wrist's strokes are minimum-jerk, so it is
   accelerating or braking nearly all the time (0.3 m/s² peaks at the pentagram's corners). A
   constant-velocity filter lags an acceleration by a·(τ_v·h + h²/2) (its velocity lags by τ_v,
   and step 4 predicts over h ≈ 40 ms): on the tracking bench its target error was ≈ 0.01 s²
   times the wrist's acceleration, most of its error, the "overshoot at the corners" and the lag
   out of them. Modelling a removes that term (the error left is the sensor noise passed), and
   keeps a larger margin when the robot gets its targets late and bunched (a loaded host). The
   orientation is not scored by the bench and keeps the simpler model.
   (A fixed noise has to choose: a low one lags, a high one passes the sensor noise nearly
   unfiltered; a One Euro filter, Casiez 2012, lags more for the same smoothing, because the
   velocity it predicts with is a low-passed derivative.)
3. A filtered reference. The filter also runs while disengaged (``track``), and the reference
   (p̂_SW,ref, Q̂_F,ref) is a state of the same filter, a fixed-point smoother: the estimate of the
   pose *at the engage* from every sample since, not the one sample at the engage, whose noise
   (~2 mm) would otherwise stay as an offset for the whole engagement. The refinement fades as the
   arm moves away (the correlation decays with the process noise) and stops ``reference_s`` after
   the engage; from then on the reference is fixed.
4. Delay compensation: the estimate at the sample time is predicted forward by v·h + a·h²/2 to
   *now* plus ``robot_lead_s``, h = now + lead − source_ts, bounded by ``max_prediction_s`` (with a
   skewed clock, h is clipped into [0, max_prediction_s]). This removes most of the transport delay
   and the 20 ms sample hold, and the lead the robot's own following needs: its governor trails a
   moving target by v²/(2·a) (4 mm at 0.2 m/s with the default 5 m/s²), which the tracking bench
   counts as error like any other lag.
5. No 50 Hz steps: when a new estimate shows up, the jump between the previous output and the
   new prediction is spread linearly over ``blend_s`` of control ticks, so the 1 kHz target is
   continuous.
6. Stale stream: if no new sample has arrived for ``stale_s`` (by local arrival time, immune to
   clock skew), the target holds; after such a gap the filter restarts at the next measurement
   instead of predicting across the gap (the reference stays).

Exactly-once: the filter's fixed point is the measured pose, so while the arm rests (the IMU
keeps streaming) the target converges to p_R0 + scale·(p_SW − p̂_SW,ref) with the reference fixed
after ``reference_s``; the tests check it to < 1 µm. After a stop the acceleration state rings
out: within ~0.1 mm a second after it, < 1 µm after 3-5 s (the constant-velocity model settled
about twice as fast).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from common.quaternion import conjugate, hamilton, multiply, normalize
from schemas.messages import ArmIncrement
from services.sync.filters import tangent
from services.sync.filters.kalman import KinematicGain
from services.sync.smoother import Pose, Smoother


@dataclass(frozen=True)
class BestParams:
    """Tuning of BestFilter; defaults from the tracking bench's sensor profile ``paper``."""

    #: Standard deviation of p_SW samples [m] (0.3° of band noise × arm segment lengths).
    position_noise_m: float = 0.0015
    #: White-jerk noise density of the wrist position at rest and in motion [m²/s⁵] (higher:
    #: follows faster changes of acceleration with less lag, passes more jitter).
    rest_position_process_noise: float = 3e-3
    moving_position_process_noise: float = 0.15
    #: Wrist speed from which the motion noise applies [m/s] (below: interpolated by speed²).
    moving_speed_m_s: float = 0.06
    #: Prior standard deviations of the wrist speed [m/s] and acceleration [m/s²] at a (re)start.
    initial_speed_m_s: float = 0.5
    initial_acceleration_m_s2: float = 1.0
    #: Standard deviation of Q_F samples, as a rotation angle per axis [rad] (0.3°).
    orientation_noise_rad: float = 0.0052
    #: White angular-acceleration noise density of the forearm, at rest and in motion [rad²/s³].
    rest_orientation_process_noise: float = 1e-4
    moving_orientation_process_noise: float = 0.03
    #: Forearm angular speed from which the motion noise applies [rad/s].
    moving_angular_speed_rad_s: float = 0.06
    #: Prior standard deviation of the forearm's angular speed at a (re)start [rad/s].
    initial_angular_speed_rad_s: float = 2.0
    #: The engage reference is refined by the samples of this long after it [s], then fixed.
    reference_s: float = 1.0
    #: How far ahead of now the target is predicted [s]: the robot takes about this long to get
    #: where it is sent (its governor follows a moving target v²/(2·a) behind, 5-20 ms at 0.1-0.2
    #: m/s and 5 m/s²), so the TCP, not just the command, is where the wrist is.
    robot_lead_s: float = 0.015
    #: Delay from a band's sampling to the host's arrival stamp that the kinematics' sample clock
    #: cannot see (the link's smallest delay: Bluetooth LE's ~8 ms plus half a 7.5 ms connection
    #: interval; ``services.kinematics.sample_clock``) [s]. Predicted over like the rest.
    sensor_latency_s: float = 0.012
    #: Longest forward prediction from the newest sample's source time [s] (lead included).
    max_prediction_s: float = 0.075
    #: Time over which a new estimate's jump is spread over the control ticks [s].
    blend_s: float = 0.01
    #: No new sample for this long (local arrival time) [s]: hold, and restart the filter.
    stale_s: float = 0.1
    #: Smallest sample spacing used (equal or reversed source timestamps) [s].
    min_sample_dt_s: float = 0.001


def stylus_params(scale: float, stylus_noise_m: float = 5e-5) -> BestParams:
    """BestParams for a desktop stylus driven at ``scale`` (a haptic device at 100x) rather than
    the wrist at 1x: its positions, speeds and accelerations are the wrist's divided by the scale
    (the same robot motion), so are the filter's; the noise it rejects is the hand's tremor on
    the stylus (``stylus_noise_m``, 0.05 mm RMS) rather than the bands' orientation noise."""
    d = BestParams()
    k = 1.0 / scale
    return replace(
        d,
        position_noise_m=stylus_noise_m,
        rest_position_process_noise=d.rest_position_process_noise * k * k,
        moving_position_process_noise=d.moving_position_process_noise * k * k,
        moving_speed_m_s=d.moving_speed_m_s * k,
        initial_speed_m_s=d.initial_speed_m_s * k,
        initial_acceleration_m_s2=d.initial_acceleration_m_s2 * k,
    )


def _adapted(rest: float, moving: float, speed: float, moving_speed: float) -> float:
    """Process noise for this speed: rest at 0, rising with speed² to moving at moving_speed."""
    return rest + (moving - rest) * min(1.0, (speed / moving_speed) ** 2)


class BestFilter(Smoother):
    """Absolute pose + adaptive Kalman (constant acceleration for the position, constant
    velocity for the orientation) with a fixed-point reference + bounded prediction + continuous
    blending (see the module doc)."""

    def __init__(self, scale: float = 1.0, params: BestParams = BestParams()):
        self.scale = float(scale)
        self.params = params
        self._pos_gain = KinematicGain(
            params.position_noise_m**2,
            (params.initial_speed_m_s**2, params.initial_acceleration_m_s2**2),
        )
        self._rot_gain = KinematicGain(
            params.orientation_noise_rad**2, (params.initial_angular_speed_rad_s**2,)
        )
        self._max_prediction_ns = int(params.max_prediction_s * 1e9)
        self._lead_ns = int((params.robot_lead_s + params.sensor_latency_s) * 1e9)
        self._blend_ns = int(params.blend_s * 1e9)
        self._stale_ns = int(params.stale_s * 1e9)
        self._min_dt_ns = int(params.min_sample_dt_s * 1e9)
        self._reference_ns = int(params.reference_s * 1e9)
        self._last: tuple[int, int] | None = (
            None  # (seq, source_ts_ns) of the newest sample filtered
        )
        self._refining = False  # the engage reference is still being refined

    # -- the estimator (Σ_S, absolute), also while disengaged --------------------------------------
    def _restart(self, increment: ArmIncrement, t_ns: int) -> None:
        """Estimate = this measurement, velocities unknown (first sample, new chain, stale gap)."""
        self._t_ns = t_ns
        self._x = np.array(increment.wrist_position_m, dtype=float)  # p̂_SW [m], Σ_S
        self._v, self._a = np.zeros(3), np.zeros(3)  # its velocity [m/s] and acceleration [m/s²]
        self._r, self._w = normalize(increment.forearm_quaternion), np.zeros(3)  # Q̂_F, [rad/s] Σ_S
        self._pos_gain.restart()
        self._rot_gain.restart()

    def _filter(self, increment: ArmIncrement) -> None:
        """One measurement into the estimator (and, while it is refined, into the reference).
        A non-finite one (a bug upstream) is ignored: it would poison the estimate for good."""
        if not all(
            map(math.isfinite, (*increment.wrist_position_m, *increment.forearm_quaternion))
        ):
            return
        if self._last is None:
            self._restart(increment, increment.source_ts_ns)
        else:
            t_ns = max(increment.source_ts_ns, self._t_ns + self._min_dt_ns)
            if increment.prev_seq == -1 or t_ns - self._t_ns > self._stale_ns:
                self._restart(increment, t_ns)
            else:
                self._step((t_ns - self._t_ns) / 1e9, increment)
                self._t_ns = t_ns
        self._last = (increment.seq, increment.source_ts_ns)
        if self._refining and self._t_ns - self._reference_t_ns > self._reference_ns:
            self._refining = False
            self._pos_gain.fix_reference()
            self._rot_gain.fix_reference()

    def _step(self, dt: float, increment: ArmIncrement) -> None:
        p = self.params
        speed = float(np.linalg.norm(self._v))
        kx, kv, ka, kr = self._pos_gain.step(
            dt,
            _adapted(
                p.rest_position_process_noise,
                p.moving_position_process_noise,
                speed,
                p.moving_speed_m_s,
            ),
        )
        x_pred = self._x + (self._v + 0.5 * dt * self._a) * dt
        innovation = np.asarray(increment.wrist_position_m) - x_pred
        self._x = x_pred + kx * innovation
        self._v = self._v + dt * self._a + kv * innovation
        self._a = self._a + ka * innovation
        if kr:
            self._x_ref = self._x_ref + kr * innovation
        angular_speed = float(np.linalg.norm(self._w))
        kx, kv, kr = self._rot_gain.step(
            dt,
            _adapted(
                p.rest_orientation_process_noise,
                p.moving_orientation_process_noise,
                angular_speed,
                p.moving_angular_speed_rad_s,
            ),
        )
        r_pred = multiply(tangent.exp(self._w * dt), self._r)
        innovation = np.array(
            tangent.log(multiply(increment.forearm_quaternion, conjugate(r_pred)))
        )
        self._r = normalize(multiply(tangent.exp(kx * innovation), r_pred))
        self._w = self._w + kv * innovation
        if kr:
            self._r_ref = normalize(multiply(tangent.exp(kr * innovation), self._r_ref))

    @property
    def reference_position_m(self) -> np.ndarray:
        """p̂_SW,ref: the filter's estimate of the wrist position at the engage [m, Σ_S]."""
        return self._x_ref

    # -- Smoother ----------------------------------------------------------------------------------
    def track(self, increment: ArmIncrement) -> None:
        self._filter(increment)

    def reset(self, p_r0, q_r0, reference: ArmIncrement) -> None:
        if self._last != (reference.seq, reference.source_ts_ns):  # not filtered up to here: start
            self._last = None
            self._filter(reference)
        self._p_r0 = np.array(p_r0, dtype=float)
        self._q_r0 = normalize(q_r0)
        self._x_ref, self._r_ref = self._x.copy(), self._r.copy()
        self._pos_gain.latch()
        self._rot_gain.latch()
        self._reference_t_ns = self._t_ns
        self._refining = True
        self._stage()
        self._shown, self._next = self._next, None
        self._sample_ts_ns = self.source_ts_ns = reference.source_ts_ns
        self._out: Pose = (self._shown.p, self._shown.q)  # the pose the last tick returned
        self._arrival_ns: int | None = None  # the tick that first showed self._shown
        self._blend_p = (0.0, 0.0, 0.0)  # [m]
        self._blend_r = (0.0, 0.0, 0.0)  # rotation vector [rad], Σ_MB

    def add(self, increment: ArmIncrement) -> None:
        self._filter(increment)
        self._stage()
        self._sample_ts_ns = increment.source_ts_ns

    def _stage(self) -> None:
        """Hand the estimate to the next tick as a target pose, in floats:
        (p_R0 + scale·(p̂ − p̂_ref), (Q̂ ⊗ Q̂_ref⁻¹) ⊗ Q_R0) and its rates."""
        s = self.scale
        self._next = _Estimate(
            self._t_ns,
            tuple((self._p_r0 + s * (self._x - self._x_ref)).tolist()),
            tuple(
                normalize(multiply(multiply(self._r, conjugate(self._r_ref)), self._q_r0)).tolist()
            ),
            tuple((s * self._v).tolist()),
            tuple((s * self._a).tolist()),
            tuple(self._w.tolist()),
        )

    # The ticks use plain floats: numpy's per-call overhead dominates on 3- and 4-vectors.
    def _render(self, now_ns: int) -> Pose:
        """The shown estimate carried to now + the robot lead (at most max_prediction_s ahead of
        its sample), plus the blend."""
        e = self._shown
        h = min(max(now_ns + self._lead_ns - e.t_ns, 0), self._max_prediction_ns) / 1e9
        (px, py, pz), (vx, vy, vz), (ax, ay, az), (wx, wy, wz) = e.p, e.v, e.a, e.w
        c = 0.5 * h * h
        p = (px + vx * h + ax * c, py + vy * h + ay * c, pz + vz * h + az * c)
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
    a: tuple[float, float, float]  # [m/s²]
    w: tuple[float, float, float]  # [rad/s], Σ_MB
