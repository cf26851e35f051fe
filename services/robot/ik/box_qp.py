"""A compiled solver of the QP IK's problem: min ½·xᵀHx + fᵀx subject to lower <= x <= upper.

Why not DAQP's Python call (which the tests hold this solver to): paced at 1 kHz in the robot's
tick, the step through it cost IK p50 42-49 µs, p99 120-200 (2026-12-18, ``python -m
teleop.bench.robot_tick --paced --ik qp``, busy host) against DLS's 16-17 / 60-95: its arguments,
workspace and result cross the interpreter every tick. A box-constrained problem of seven
variables is small enough to solve inside the kernel's one call.

Primal active set (Nocedal & Wright, 16.5), for bounds only: from a feasible point, solve the
equality problem on the free variables (Cholesky of H's free block), step towards it until a bound
blocks (that variable joins the active set), and when the free optimum is feasible release the
bound variable whose multiplier has the wrong sign, most violated first. Each iteration adds or
drops one variable, so 2·n + a few iterations suffice from any start; warm-started from the last
tick's active set it ends in one or two. ``H`` must be positive definite (the damping makes it).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from services.robot.dls_kernel import solve_spd

_MAX_ITERATIONS = 50


@njit(cache=True)
def _solve_free(H, f, x, free):
    """Minimiser over the free variables with the others fixed at x:
    H_FF·x_F = −(f_F + H_FB·x_B)."""
    index = np.nonzero(free)[0]
    m = index.shape[0]
    A = np.empty((m, m))
    b = np.empty(m)
    n = x.shape[0]
    for a in range(m):
        i = index[a]
        acc = -f[i]
        for j in range(n):
            if not free[j]:
                acc -= H[i, j] * x[j]
        b[a] = acc
        for c in range(m):
            A[a, c] = H[i, index[c]]
    b = solve_spd(A, b)  # H is symmetric positive definite, and so is every principal block
    out = x.copy()
    for a in range(m):
        out[index[a]] = b[a]
    return out


@njit(cache=True)
def solve_box_qp(H, f, lower, upper, x, at_bound):
    """Solve in place: ``x`` (n) in, a feasible start after clipping, out the minimiser;
    ``at_bound`` (n, int8): in, the warm start's active set (−1 lower, +1 upper, 0 free), out the
    solution's. Returns the iterations taken
    (−1 if the limit was reached: ``x`` is then feasible, not optimal)."""
    n = x.shape[0]
    for j in range(n):
        if at_bound[j] < 0 or x[j] <= lower[j]:
            x[j], at_bound[j] = lower[j], -1
        elif at_bound[j] > 0 or x[j] >= upper[j]:
            x[j], at_bound[j] = upper[j], 1
        if lower[j] == upper[j]:
            x[j], at_bound[j] = lower[j], -1
    free = np.empty(n, dtype=np.bool_)
    for iteration in range(_MAX_ITERATIONS):
        for j in range(n):
            free[j] = at_bound[j] == 0
        target = _solve_free(H, f, x, free)
        # step from x towards target until a free variable meets a bound
        alpha, blocking = 1.0, -1
        for j in range(n):
            if free[j]:
                d = target[j] - x[j]
                if d > 0.0 and target[j] > upper[j]:
                    t = (upper[j] - x[j]) / d
                    if t < alpha:
                        alpha, blocking = t, j
                elif d < 0.0 and target[j] < lower[j]:
                    t = (lower[j] - x[j]) / d
                    if t < alpha:
                        alpha, blocking = t, j
        for j in range(n):
            if free[j]:
                x[j] += alpha * (target[j] - x[j])
        if blocking >= 0:
            d = target[blocking] - x[blocking]
            x[blocking] = upper[blocking] if target[blocking] > upper[blocking] else lower[blocking]
            at_bound[blocking] = 1 if target[blocking] > upper[blocking] else -1
            continue
        # the free optimum is feasible: release the bound variable whose gradient pulls it inside
        worst, release = 0.0, -1
        for j in range(n):
            if at_bound[j] != 0 and lower[j] < upper[j]:
                g = f[j]
                for k in range(n):
                    g += H[j, k] * x[k]
                violation = g * at_bound[j]  # > 0: the cost falls moving inside
                if violation > worst + 1e-18:
                    worst, release = violation, j
        if release < 0:
            return iteration + 1
        at_bound[release] = 0
    return -1
