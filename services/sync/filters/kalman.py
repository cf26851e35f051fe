"""Kalman gains of a kinematic model (constant velocity or constant acceleration) with a reference
state, shared by the three axes of an isotropic signal."""

from __future__ import annotations

from math import factorial


class KinematicGain:
    """Covariance recursion of the 1-D model (x, x', …, x⁽ⁿ⁻¹⁾, x_ref), measuring x, driven by white
    noise on x⁽ⁿ⁾: n = 2 is constant velocity (white acceleration), n = 3 constant acceleration
    (white jerk).

    x_ref is the value x had at one chosen instant (the engage): a constant state whose estimate
    every later measurement refines through its correlation with x (a fixed-point smoother). So
    the reference the target moves from is an estimate over many samples, not the one noisy
    sample at the engage, and the refinement fades by itself once the signal moves away (the
    correlation decays with the process noise).

    Over a step of dt [s] the state moves by F_ij = dt^(j−i)/(j−i)! and gains the process noise
    Q_ij = q·dt^m / (m·(n−1−i)!·(n−1−j)!), m = 2n−1−i−j (CV: q·[[dt³/3, dt²/2], [dt²/2, dt]]),
    with q the noise density of x⁽ⁿ⁾ [u²/s^(2n−1)], given per step (the caller may adapt it); the
    measurement variance is r [u²]; u is the signal's unit (m for positions, rad for rotation
    vectors). With the same q and r on every axis the covariance, and so the gain, is the same
    for all three: one recursion serves a 3-vector. It runs at 50 Hz per signal.
    """

    def __init__(self, measurement_variance: float, initial_derivative_variances):
        """``initial_derivative_variances``: of x', …, x⁽ⁿ⁻¹⁾ at a (re)start (n − 1 values)."""
        v0 = [float(v) for v in initial_derivative_variances]
        if measurement_variance <= 0 or not v0 or min(v0) < 0:
            raise ValueError(
                "measurement variance must be > 0, derivative variances >= 0 (at least one)"
            )
        self.r = float(measurement_variance)
        self.n = n = len(v0) + 1
        self._v0 = v0
        # Plain floats, not numpy: numpy's per-call overhead on 3×3/4×4 matrices made a step ~30x
        # slower, and it runs on the sync's 1 kHz control thread.
        self._f_terms = [(i, j, 1.0 / factorial(j - i)) for i in range(n) for j in range(i + 1, n)]
        self._q_terms = [
            (
                i,
                j,
                2 * n - 1 - i - j,
                1.0 / ((2 * n - 1 - i - j) * factorial(n - 1 - i) * factorial(n - 1 - j)),
            )
            for i in range(n)
            for j in range(n)
        ]
        self._p = [[0.0] * (n + 1) for _ in range(n + 1)]  # covariance of (x, x', …, x_ref)
        self.restart()

    def restart(self) -> None:
        """x known exactly (it is the first measurement), its derivatives unknown; a reference,
        if latched before, keeps its estimate but no longer correlates with x."""
        n, p = self.n, self._p
        prr = p[n][n]
        for i in range(n + 1):
            for j in range(n + 1):
                p[i][j] = 0.0
        for i, v in enumerate(self._v0, start=1):
            p[i][i] = v
        p[n][n] = prr

    def latch(self) -> None:
        """The reference is x now: it starts with x's estimate and covariance."""
        n, p = self.n, self._p
        for i in range(n):
            p[n][i] = p[i][n] = p[0][i]
        p[n][n] = p[0][0]

    def fix_reference(self) -> None:
        """From now on the reference is a constant: later measurements no longer refine it."""
        n, p = self.n, self._p
        for i in range(n):
            p[n][i] = p[i][n] = 0.0

    def step(self, dt: float, q: float) -> list[float]:
        """Predict over dt [s] with process noise q, update with one measurement; return the
        gains (k_x, k_x' [1/s], …, k_ref) of the innovation."""
        n, p = self.n, self._p
        powers = [dt**k for k in range(2 * n)]
        # P ← F P Fᵀ: rows, then columns (F = identity + the Taylor terms above its diagonal)
        fp = [row[:] for row in p]
        for i, j, c in self._f_terms:
            f = c * powers[j - i]
            row_j, row_i = p[j], fp[i]
            for k in range(n + 1):
                row_i[k] += f * row_j[k]
        fpf = [row[:] for row in fp]
        for i, j, c in self._f_terms:
            f = c * powers[j - i]
            for k in range(n + 1):
                fpf[k][i] += f * fp[k][j]
        for i, j, m, c in self._q_terms:
            fpf[i][j] += q * c * powers[m]
        s = fpf[0][0] + self.r
        gain = [fpf[i][0] / s for i in range(n + 1)]
        row0 = fpf[0]
        self._p = [[fpf[i][j] - gain[i] * row0[j] for j in range(n + 1)] for i in range(n + 1)]
        return gain
