"""Kalman gains of a constant-velocity model with a reference state, shared by the three axes of an
isotropic signal."""

from __future__ import annotations


class ConstantVelocityGain:
    """Covariance recursion of the 1-D model (x, v, x_ref), measuring x, driven by white acceleration.

    x_ref is the value x had at one chosen instant (the engage): a constant state whose estimate
    every later measurement refines through its correlation with x (a fixed-point smoother). So
    the reference the target moves from is an estimate over many samples, not the one noisy
    sample at the engage, and the refinement fades by itself once the signal moves away (the
    correlation decays with the process noise).

    Over a step of dt [s] the process noise is Q = q·[[dt³/3, dt²/2], [dt²/2, dt]] on (x, v), with
    q the acceleration noise density [u²/s³], given per step (the caller may adapt it); the
    measurement variance is r [u²]; u is the signal's unit (m for positions, rad for rotation
    vectors). With the same q and r on every axis the covariance, and so the gain, is the same
    for all three: one 3×3 recursion serves a 3-vector. Plain floats: it runs at 50 Hz per signal.
    """

    def __init__(self, measurement_variance: float, initial_velocity_variance: float):
        if measurement_variance <= 0 or initial_velocity_variance < 0:
            raise ValueError("measurement variance must be > 0, velocity variance >= 0")
        self.r = measurement_variance
        self.v0 = initial_velocity_variance
        self.prr = 0.0
        self.restart()

    def restart(self) -> None:
        """x known exactly (it is the first measurement), v unknown with variance v0; a
        reference, if latched before, keeps its estimate but no longer correlates with x."""
        self.pxx, self.pxv, self.pvv = 0.0, 0.0, self.v0
        self.prx, self.prv = 0.0, 0.0

    def latch(self) -> None:
        """The reference is x now: it starts with x's estimate and covariance."""
        self.prx, self.prv, self.prr = self.pxx, self.pxv, self.pxx

    def fix_reference(self) -> None:
        """From now on the reference is a constant: later measurements no longer refine it."""
        self.prx, self.prv = 0.0, 0.0

    def step(self, dt: float, q: float) -> tuple[float, float, float]:
        """Predict over dt [s] with process noise q, update with one measurement; return the
        gains (k_x, k_v [1/s], k_ref) of the innovation."""
        pxx = self.pxx + 2.0 * dt * self.pxv + dt * dt * self.pvv + q * dt**3 / 3.0
        pxv = self.pxv + dt * self.pvv + q * dt * dt / 2.0
        pvv = self.pvv + q * dt
        prx = self.prx + dt * self.prv
        prv = self.prv
        s = pxx + self.r
        kx, kv, kr = pxx / s, pxv / s, prx / s
        self.pxx, self.pxv, self.pvv = (1.0 - kx) * pxx, (1.0 - kx) * pxv, pvv - kv * pxv
        self.prx, self.prv, self.prr = prx - kr * pxx, prv - kr * pxv, self.prr - kr * prx
        return kx, kv, kr
