"""Kalman gains of a constant-velocity model, shared by the three axes of an isotropic signal."""

from __future__ import annotations


class ConstantVelocityGain:
    """Covariance recursion of the 1-D model (x, v), measuring x, driven by white acceleration.

    Over a step of dt [s] the process noise is Q = q·[[dt³/3, dt²/2], [dt²/2, dt]] with q the
    acceleration noise density [u²/s³]; the measurement variance is r [u²]; u is the signal's unit
    (m for positions, rad for rotation vectors). With the same q and r on every axis the
    covariance, and so the gain, is the same for all three: one 2×2 recursion serves a 3-vector.
    Plain floats: it runs at 50 Hz per signal, but cheaply.
    """

    def __init__(self, process_noise: float, measurement_variance: float, initial_velocity_variance: float):
        if process_noise <= 0 or measurement_variance <= 0 or initial_velocity_variance < 0:
            raise ValueError("process noise and measurement variance must be > 0, velocity variance >= 0")
        self.q = process_noise
        self.r = measurement_variance
        self.v0 = initial_velocity_variance
        self.reset()

    def reset(self) -> None:
        """Position known exactly (it is the reference), velocity unknown with variance v0."""
        self.pxx, self.pxv, self.pvv = 0.0, 0.0, self.v0

    def step(self, dt: float) -> tuple[float, float]:
        """Predict over dt [s], update with one measurement; return the gains (k_x, k_v [1/s])."""
        q = self.q
        pxx = self.pxx + 2.0 * dt * self.pxv + dt * dt * self.pvv + q * dt**3 / 3.0
        pxv = self.pxv + dt * self.pvv + q * dt * dt / 2.0
        pvv = self.pvv + q * dt
        s = pxx + self.r
        kx, kv = pxx / s, pxv / s
        self.pxx, self.pxv, self.pvv = (1.0 - kx) * pxx, (1.0 - kx) * pxv, pvv - kv * pxv
        return kx, kv
