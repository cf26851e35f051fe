"""What an armband's IMU and its Bluetooth link do to the true arm motion.

A band measures its orientation w.r.t. its own inertial frame Σ_I, which differs from Σ_S by a
heading (yaw) that nobody knows and that drifts (no magnetometer), and its fusion tilts under
linear acceleration; the band sits rolled and tilted on its limb, and its strap slips now and then:

    Q_meas(t) = Rz(ψ0 + ψ_drift(t)) ⊗ T(t) ⊗ Q_band(t) ⊗ Rx(φ + slips(t)) ⊗ Ry(θ) ⊗ Exp(n(t))

- Q_band: the band's true orientation in Σ_S (``sim.body``: the limb's, minus what soft tissue
  does not pass on of its axial rotation);
- T(t) = Exp(τ-low-passed k·(z × a_lin)/g): the fused "up" pulled towards the specific force;
- φ, θ: mount roll and tilt, fixed; slips: steps in roll at Poisson times;
- n ~ N(0, σ² I) per axis (white);

quantised to the Myo's int16 / 16384. Bluetooth delivers the samples later, in order, by
``base_latency`` + an exponentially distributed jitter (capped), at the next connection event,
sometimes together with the next one (bunched), sometimes not at all (lost); the host stamps them
on arrival (``sim.virtual``). Parameters and units: ``sim.profile.SensorProfile``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from common.quaternion import from_rotation, to_rotation
from sim.profile import SensorProfile

#: Myo quaternion resolution (int16 / 16384).
MYO_QUATERNION_SCALE = 16384.0


class BandImu:
    """One band's orientation measurement (see the module doc). Call :meth:`measure` with
    increasing times across calls (drift, slips and the fusion's tilt are processes in time)."""

    def __init__(self, profile: SensorProfile, rng: np.random.Generator):
        self.profile = profile
        self._rng = rng
        self.yaw_offset_deg = float(rng.uniform(-1, 1) * profile.max_yaw_offset_deg)
        self.drift_rate_deg_per_s = float(
            rng.choice([-1.0, 1.0]) * profile.yaw_drift_deg_per_min / 60.0
        )
        # Drawn only when used, so the other profiles' random streams are unchanged.
        self.mount_roll_deg = (
            float(rng.uniform(-1, 1) * profile.max_mount_roll_deg)
            if profile.max_mount_roll_deg
            else 0.0
        )
        self.mount_tilt_deg = (
            float(rng.uniform(-1, 1) * profile.max_mount_tilt_deg)
            if profile.max_mount_tilt_deg
            else 0.0
        )
        self._walk_deg = 0.0
        self._last_t_s: float | None = None
        self._slip_deg = 0.0  # roll accumulated by the slips so far
        self._next_slip_s = self._slip_interval_s()
        self._tilt = np.zeros(3)  # the fusion's tilt error, rotation vector [rad] in Σ_I

    def _slip_interval_s(self) -> float:
        rate = self.profile.strap_slips_per_min / 60.0
        return (
            float(self._rng.exponential(1.0 / rate))
            if rate > 0 and self.profile.strap_slip_deg > 0
            else np.inf
        )

    def heading_deg(self, t_s: np.ndarray) -> np.ndarray:
        """Yaw of Σ_I relative to Σ_S [deg] at increasing times ``t_s`` (offset + drift); advances
        the random walk."""
        t = np.asarray(t_s, dtype=float)
        walk = np.full(len(t), self._walk_deg)
        if self.profile.yaw_random_walk_deg_per_sqrt_min > 0 and len(t):
            previous = np.concatenate(
                [[t[0] if self._last_t_s is None else self._last_t_s], t[:-1]]
            )
            dt_min = np.maximum(t - previous, 0.0) / 60.0
            steps = (
                self._rng.normal(0.0, 1.0, len(t))
                * self.profile.yaw_random_walk_deg_per_sqrt_min
                * np.sqrt(dt_min)
            )
            walk = self._walk_deg + np.cumsum(steps)
            self._walk_deg = float(walk[-1])
        return self.yaw_offset_deg + self.drift_rate_deg_per_s * t + walk

    def roll_deg(self, t_s: np.ndarray) -> np.ndarray:
        """The band's roll on its limb [deg] at increasing times: mount plus the slips so far."""
        out = np.empty(len(t_s))
        for i, t in enumerate(np.asarray(t_s, dtype=float)):
            while t >= self._next_slip_s:
                self._slip_deg += float(self._rng.normal(0.0, self.profile.strap_slip_deg))
                self._next_slip_s += self._slip_interval_s()
            out[i] = self.mount_roll_deg + self._slip_deg
        return out

    def tilt_error(self, t_s: np.ndarray, accel_m_s2: np.ndarray) -> Rotation:
        """The fusion's tilt error at increasing times, from the band's linear acceleration
        (n, 3) [m/s², Σ_S]: first-order lag of k·(z × a)/g (small angles)."""
        p = self.profile
        target = p.tilt_error_gain * np.cross([0.0, 0.0, 1.0], accel_m_s2) / 9.81
        out = np.empty_like(target)
        previous = self._last_t_s
        for i, t in enumerate(np.asarray(t_s, dtype=float)):
            dt = 0.0 if previous is None else max(t - previous, 0.0)
            self._tilt += (1.0 - np.exp(-dt / p.tilt_error_time_constant_s)) * (
                target[i] - self._tilt
            )
            out[i] = self._tilt
            previous = t
        return Rotation.from_rotvec(out)

    def measure(self, t_s, q_true, accel_m_s2=None) -> np.ndarray:
        """Q_meas ((n, 4), w x y z) at increasing times ``t_s`` [s] of the band's true Σ_S
        orientations ``q_true``; ``accel_m_s2`` (n, 3): its linear acceleration
        (for the tilt error)."""
        p = self.profile
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        r = Rotation.from_euler("z", self.heading_deg(t)[:, None], degrees=True)
        if p.tilt_error_gain > 0 and accel_m_s2 is not None:
            r = r * self.tilt_error(t, np.atleast_2d(accel_m_s2))
        r = r * to_rotation(np.atleast_2d(q_true))
        if self.mount_roll_deg or p.strap_slips_per_min:
            r = r * Rotation.from_euler("x", self.roll_deg(t)[:, None], degrees=True)
        if self.mount_tilt_deg:
            r = r * Rotation.from_euler("y", self.mount_tilt_deg, degrees=True)
        if p.orientation_noise_deg > 0:
            r = r * Rotation.from_rotvec(
                self._rng.normal(0.0, np.radians(p.orientation_noise_deg), (len(t), 3))
            )
        if len(t):
            self._last_t_s = float(t[-1])
        q = from_rotation(r)
        if p.quantise:
            q = np.round(q * MYO_QUATERNION_SCALE) / MYO_QUATERNION_SCALE
        return q


class BluetoothLink:
    """Host arrival times of one band's notifications: in order, late, at BLE connection events,
    sometimes bunched or lost.

    :meth:`send` takes each sample's sampling time [ns, host clock] in order and returns the
    (arrival time, item) pairs that became known, which may be none (lost, or waiting for the next
    to bunch with). With a connection interval, a notification reaches the host at the first
    connection event (a grid of random phase) after it is ready, so several can arrive at once.
    """

    def __init__(self, profile: SensorProfile, rng: np.random.Generator):
        self.profile = profile
        self._rng = rng
        self._interval_ns = int(profile.connection_interval_ms * 1e6)
        self._event_phase_ns = int(rng.uniform(0, self._interval_ns)) if self._interval_ns else 0
        self._last_delivery_ns = 0
        self._waiting: list = []  # items held back to arrive with the next one
        self.lost = 0
        self.bunched = 0

    def _next_event_ns(self, ready_ns: int) -> int:
        if not self._interval_ns:
            return ready_ns
        k = -(-(ready_ns - self._event_phase_ns) // self._interval_ns)  # ceil
        return self._event_phase_ns + k * self._interval_ns

    def send(self, source_ns: int, item) -> list[tuple[int, object]]:
        p = self.profile
        if p.loss_probability and self._rng.random() < p.loss_probability:
            self.lost += 1
            return []
        jitter = (
            min(self._rng.exponential(p.jitter_mean_ms), p.jitter_max_ms)
            if p.jitter_mean_ms
            else 0.0
        )
        ready = source_ns + int((p.base_latency_ms + jitter) * 1e6)
        delivery = max(self._next_event_ns(ready), self._last_delivery_ns)
        if p.bunch_probability and not self._waiting and self._rng.random() < p.bunch_probability:
            self._waiting.append(item)
            self.bunched += 1
            return []
        out = [(delivery, held) for held in self._waiting] + [(delivery, item)]
        self._waiting.clear()
        self._last_delivery_ns = delivery
        return out


class SineWander:
    """A smooth random signal per axis: a sum of sinusoids of random frequency in a band and random
    phase, scaled to an RMS. A closed-form function of time, so every consumer (bands at 50 Hz,
    ground truth at 100 Hz) sees the same motion."""

    COMPONENTS = 4

    def __init__(
        self, rng: np.random.Generator, rms: float, band_hz: tuple[float, float], axes: int = 3
    ):
        lo, hi = band_hz
        self._freq_hz = rng.uniform(lo, hi, (axes, self.COMPONENTS))
        self._phase = rng.uniform(0, 2 * np.pi, (axes, self.COMPONENTS))
        self._amp = rms / np.sqrt(
            self.COMPONENTS / 2
        )  # the RMS of a sum of K unit sinusoids is sqrt(K/2)

    def __call__(self, t_s) -> np.ndarray:
        """(n, axes) values at times ``t_s`` [s]."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        arg = 2 * np.pi * self._freq_hz[None] * t[:, None, None] + self._phase[None]
        return self._amp * np.sin(arg).sum(axis=2)


class Tremor:
    """Physiological tremor: the whole arm sways about the shoulder by a small rotation whose
    components (per axis of Σ_S) wander in the tremor band (:class:`SineWander`).

    Scaled so that a wrist at ``reach_m`` moves ``tremor_rms_mm`` RMS along each axis normal to
    the arm. (A rotation rather than a wrist displacement: near the straight reference pose, a
    displacement towards the shoulder would need a large elbow flexion.)
    """

    def __init__(self, profile: SensorProfile, rng: np.random.Generator, reach_m: float):
        self._wander = SineWander(
            rng, profile.tremor_rms_mm * 1e-3 / reach_m, profile.tremor_band_hz
        )

    def rotation(self, t_s) -> Rotation:
        """The arm's tremor rotation about the shoulder at times ``t_s`` [s] (n rotations)."""
        return Rotation.from_rotvec(self._wander(t_s))
