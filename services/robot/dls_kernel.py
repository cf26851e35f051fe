"""One DLS IK step of a serial chain of revolute joints, compiled (numba): the arithmetic of
:class:`services.robot.ik.DlsIk`, which documents the step and owns the numbers it runs on.

Why compiled, and why the kinematics too: paced at 1 kHz, the step written as ~60 NumPy, SciPy and
Pinocchio calls cost several times its back-to-back time, because between ticks the CPU's caches
lose the interpreter's and bindings' dispatch code. Here a tick's IK is one call into compact
machine code: the step, then the kinematics of its result, which the next tick starts from
(measurements: docs/realtime.md). The chain's joint placements are read from the Pinocchio model
(one description), and tests hold the kinematics to Pinocchio's.

The singular values come from a cyclic Jacobi eigen-decomposition of JᵀJ (7×7), not LAPACK: for
a matrix this small LAPACK's set-up dominates, while Jacobi started from the last tick's
eigenvectors converges in a sweep or two. It gives all seven right singular vectors, the
null-space one included, and stays robust at a singularity; squaring costs accuracy only for σ
near √ε·σ_max, far beyond the halt at κ = 30. Small products are plain loops: numba's ``@`` calls
BLAS, whose set-up outweighs a 7×7 product.

Arrays are float64; lengths in m, angles in rad, Σ_MB (base) frame, steps per tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: bits of ``ik_step``'s result
JOINT_LIMIT = 1  # a joint was held to its braking step before its position limit
LIMITED = 2  # the step was cut short (step caps, joint limits, singularity)
SINGULARITY_SLOWDOWN = 4  # κ above the slow-down threshold
SINGULARITY_HALT = 8  # the step would have reached κ = halt threshold: not taken
NOT_FINITE = 16  # the step came out NaN or infinite (a non-finite input): not taken

#: rows of the ``limits`` array (per joint, rad or rad per tick)
LOWER, UPPER, FREE_LOWER, FREE_UPPER, ACCEL_STEP, INV_ACCEL_STEP, INV_STEP_CAP, HOME = range(8)
#: entries of the ``gains`` array
GAIN, POSTURE_GAIN, DAMPING_SQ, MAX_TCP_STEP, MAX_TCP_ROTATION, SLOWDOWN_COND, HALT_COND, PERIOD = (
    range(8)
)
#: entries of the ``report`` array
CONDITION, POSITION_ERROR, ORIENTATION_ERROR = range(3)

_JACOBI_SWEEPS = 30  # cyclic sweeps at most; a 7×7 converges to ε in 5-8


@njit(cache=True)
def matmul(A, B):
    """A·B by plain loops (see the module's docstring)."""
    n, k = A.shape
    m = B.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for r in range(k):
                acc += A[i, r] * B[r, j]
            out[i, j] = acc
    return out


@njit(cache=True)
def matvec(A, x):
    """A·x by plain loops (as :func:`matmul`)."""
    n, k = A.shape
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for r in range(k):
            acc += A[i, r] * x[r]
        out[i] = acc
    return out


# The kernels keep the GIL (numba's default): released for a few µs, it would let the robot's zenoh
# thread in (converting a target: ~20 µs), and the control tick would wait for it to give it back.
# The entry points are compiled for the layouts they meet (or loaded from numba's cache) at import,
# never inside a control tick: row-major arrays, a column-major target rotation (Pinocchio's
# matrices are), and any layout at all, which is slower to call (numba converts the arguments).
#: numba types of row-major float64 vectors, matrices and 3-D arrays (for :func:`signatures`)
VECTOR, MATRIX, ARRAY3 = "float64[::1]", "float64[:, ::1]", "float64[:, :, ::1]"
_ANY = {
    VECTOR: "float64[:]",
    MATRIX: "float64[:, :]",
    ARRAY3: "float64[:, :, :]",
    "rotation": "float64[:, :]",
}
_COLUMN_MAJOR = "float64[::1, :]"


def signatures(result: str, *args: str) -> list[str]:
    """numba signatures ``result(args)``: with row-major arrays, the matrices named ``"rotation"``
    row-major too; with those column-major; and with every array of any layout."""
    exact = [MATRIX if a == "rotation" else a for a in args]
    column = [_COLUMN_MAJOR if a == "rotation" else a for a in args]
    anything = [_ANY.get(a, a) for a in args]
    return list(dict.fromkeys(f"{result}({', '.join(sig)})" for sig in (exact, column, anything)))


@njit(signatures("void", VECTOR, ARRAY3, MATRIX, MATRIX, VECTOR, MATRIX), cache=True)
def chain_kinematics(q, rotations, translations, J, position, rotation):
    """TCP pose and 6×7 Jacobian of a serial chain of revolute-z joints.

    ``rotations`` (8, 3, 3) / ``translations`` (8, 3): each joint's placement in its parent's frame,
    the last row the TCP's in the last joint's. Fills ``position`` (3) / ``rotation`` (3×3), the TCP
    in the base frame, and ``J`` (6×7; linear over angular, base-aligned axes at the TCP).
    """
    # No allocation: ``rotation`` / ``position`` hold each joint's frame on the way out, and J's
    # columns its origin (linear rows, until the TCP is known) and axis (angular rows).
    R, p = rotation, position
    R[:] = 0.0
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0
    p[:] = 0.0
    n = q.shape[0]
    for j in range(n + 1):
        B, t = rotations[j], translations[j]
        for i in range(3):  # p += R·t, R = R·B (row by row, in place)
            a0, a1, a2 = R[i, 0], R[i, 1], R[i, 2]
            p[i] += a0 * t[0] + a1 * t[1] + a2 * t[2]
            for k in range(3):
                R[i, k] = a0 * B[0, k] + a1 * B[1, k] + a2 * B[2, k]
        if j == n:  # the TCP
            break
        c, s = math.cos(q[j]), math.sin(q[j])
        for i in range(3):  # R = R·Rz(q)
            x, y = R[i, 0], R[i, 1]
            R[i, 0], R[i, 1] = c * x + s * y, c * y - s * x
            J[i, j] = p[i]
            J[3 + i, j] = R[i, 2]
    for j in range(n):  # linear part: axis × (TCP − origin)
        r0, r1, r2 = p[0] - J[0, j], p[1] - J[1, j], p[2] - J[2, j]
        z0, z1, z2 = J[3, j], J[4, j], J[5, j]
        J[0, j] = z1 * r2 - z2 * r1
        J[1, j] = z2 * r0 - z0 * r2
        J[2, j] = z0 * r1 - z1 * r0


@njit(cache=True)
def symmetric_eigen(A, V):
    """Eigenvalues (descending) of the symmetric matrix ``A`` by cyclic Jacobi rotations.

    ``V``: on entry an orthogonal guess of the eigenvectors (columns), on return the eigenvectors,
    in the order of the values. From the identity a 7×7 takes 6-8 sweeps; from the last tick's
    eigenvectors (the Jacobian changes little in 1 ms) 1-2. ``A`` is not changed.
    """
    n = A.shape[0]
    A = matmul(V.T, matmul(A, V))
    for _ in range(_JACOBI_SWEEPS):
        off = 0.0
        for i in range(n):
            for k in range(i + 1, n):
                off += A[i, k] * A[i, k]
        scale = 0.0
        for i in range(n):
            scale += A[i, i] * A[i, i]
        if off <= 1e-30 * max(1.0, scale + 2.0 * off):
            break
        for i in range(n - 1):
            for k in range(i + 1, n):
                if A[i, k] == 0.0:
                    continue
                theta = (A[k, k] - A[i, i]) / (2.0 * A[i, k])
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for m in range(n):  # A <- A·G (columns i, k)
                    a_mi, a_mk = A[m, i], A[m, k]
                    A[m, i], A[m, k] = c * a_mi - s * a_mk, s * a_mi + c * a_mk
                for m in range(n):  # A <- Gᵀ·A (rows i, k)
                    a_im, a_km = A[i, m], A[k, m]
                    A[i, m], A[k, m] = c * a_im - s * a_km, s * a_im + c * a_km
                for m in range(n):
                    v_mi, v_mk = V[m, i], V[m, k]
                    V[m, i], V[m, k] = c * v_mi - s * v_mk, s * v_mi + c * v_mk
    values = np.empty(n)
    for i in range(n):
        values[i] = A[i, i]
    for i in range(n - 1):  # selection sort, descending, V's columns along
        best = i
        for k in range(i + 1, n):
            if values[k] > values[best]:
                best = k
        if best != i:
            values[i], values[best] = values[best], values[i]
            for m in range(n):
                V[m, i], V[m, best] = V[m, best], V[m, i]
    return values


@njit(cache=True)
def condition_from_eigen(sigma_sq, rank):
    """κ = σ_max / σ_min from the eigenvalues σ² of JᵀJ (descending) of a full-``rank`` J; inf at a
    singularity (σ_min <= 1e-12)."""
    smallest = sigma_sq[rank - 1]
    return math.sqrt(sigma_sq[0] / smallest) if smallest > 1e-24 else math.inf


@njit(cache=True)
def condition_number(J, guess):
    """κ(J) = σ_max / σ_min of a wide Jacobian (inf at a singularity); ``guess``: an orthogonal
    first guess of JᵀJ's eigenvectors (not changed), e.g. those of a Jacobian near this one."""
    return condition_from_eigen(symmetric_eigen(matmul(J.T, J), guess.copy()), J.shape[0])


@njit(cache=True)
def solve_spd(A, b):
    """x with A·x = b for a symmetric positive definite A
    (Cholesky; LAPACK's set-up outweighs a 6×6)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = math.sqrt(acc) if i == j else acc / L[j, j]
    x = b.copy()
    for i in range(n):  # L·y = b
        for k in range(i):
            x[i] -= L[i, k] * x[k]
        x[i] /= L[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ·x = y
        for k in range(i + 1, n):
            x[i] -= L[k, i] * x[k]
        x[i] /= L[i, i]
    return x


@njit(cache=True)
def rotation_log(R, out):
    """Rotation vector [rad] of the rotation matrix ``R`` into ``out[0:3]`` (as pin.log3), through
    its quaternion (Shepperd's method), exact near 0 and π alike."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > R[0, 0] and trace > R[1, 1] and trace > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = (
            0.25 * s,
            (R[2, 1] - R[1, 2]) / s,
            (R[0, 2] - R[2, 0]) / s,
            (R[1, 0] - R[0, 1]) / s,
        )
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (
            (R[2, 1] - R[1, 2]) / s,
            0.25 * s,
            (R[0, 1] + R[1, 0]) / s,
            (R[0, 2] + R[2, 0]) / s,
        )
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (
            (R[0, 2] - R[2, 0]) / s,
            (R[0, 1] + R[1, 0]) / s,
            0.25 * s,
            (R[1, 2] + R[2, 1]) / s,
        )
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (
            (R[1, 0] - R[0, 1]) / s,
            (R[0, 2] + R[2, 0]) / s,
            (R[1, 2] + R[2, 1]) / s,
            0.25 * s,
        )
    if w < 0.0:  # the shorter way round
        w, x, y, z = -w, -x, -y, -z
    norm = math.sqrt(x * x + y * y + z * z)
    factor = 2.0 * math.atan2(norm, w) / norm if norm > 1e-12 else 2.0 / w
    out[0], out[1], out[2] = factor * x, factor * y, factor * z


@njit(cache=True)
def step_scale(J, dq, limits, gains):
    """Largest factor <= 1 keeping every joint step and the TCP step (J·dq) within their caps."""
    joint_ratio = 0.0
    for j in range(dq.shape[0]):
        joint_ratio = max(joint_ratio, abs(dq[j] * limits[INV_STEP_CAP, j]))
    scale = 1.0 / joint_ratio if joint_ratio > 1.0 else 1.0
    linear = angular = 0.0
    for i in range(6):
        v = 0.0
        for j in range(dq.shape[0]):
            v += J[i, j] * dq[j]
        if i < 3:
            linear += v * v
        else:
            angular += v * v
    linear, angular = math.sqrt(linear), math.sqrt(angular)
    if linear > gains[MAX_TCP_STEP]:
        scale = min(scale, gains[MAX_TCP_STEP] / linear)
    if angular > gains[MAX_TCP_ROTATION]:
        scale = min(scale, gains[MAX_TCP_ROTATION] / angular)
    return scale


@njit(cache=True)
def braking_step(distance, accel_step):
    """Largest step per tick from which a joint still stops within ``distance`` braking at
    ``accel_step`` (a·dt²) per tick² (n steps cover a·dt²·n(n+1)/2, as services.robot.motion);
    never more than the distance itself."""
    distance = max(distance, 0.0)
    n = (math.sqrt(1.0 + 8.0 * distance / accel_step) - 1.0) / 2.0
    return min(n * accel_step, distance)


@njit(cache=True)
def resolve_blocked(J, task, dq_clipped, blocked, damping_sq):
    """Blocked joints frozen at their bound; the free joints take the rest of the task step
    (DLS)."""
    J_free = J.copy()
    residual = task.copy()
    for j in range(J.shape[1]):
        if blocked[j]:
            J_free[:, j] = 0.0
            residual -= J[:, j] * dq_clipped[j]
    dq_free = matvec(
        J_free.T, solve_spd(matmul(J_free, J_free.T) + damping_sq * np.eye(J.shape[0]), residual)
    )
    return np.where(blocked, dq_clipped, dq_free)


@njit(
    signatures(
        "int64",
        VECTOR,
        MATRIX,
        VECTOR,
        MATRIX,
        VECTOR,
        "rotation",
        VECTOR,
        MATRIX,
        VECTOR,
        ARRAY3,
        MATRIX,
        VECTOR,
        MATRIX,
        VECTOR,
        VECTOR,
    ),
    cache=True,
)
def ik_step(
    q,
    J,
    tcp_position,
    tcp_rotation,
    target_position,
    target_rotation,
    target_twist,
    limits,
    gains,
    rotations,
    translations,
    previous_dq,
    eigenvectors,
    q_next,
    report,
):
    """One bounded DLS step from ``q`` (whose kinematics are ``J``, ``tcp_*``) towards the target.

    ``target_twist`` (6: [m/s], [rad/s]) is fed forward over one period. Writes the new command into
    ``q_next``, the step into ``previous_dq`` (the next tick's acceleration limit starts from it)
    and the right singular vectors of J into ``eigenvectors`` (7×7, the next tick's first guess), κ
    and the pose error before the step into ``report``, and the kinematics of ``q_next`` into ``J``
    and ``tcp_*`` (the next tick starts from them: one call per tick); returns the status bits.
    """
    n, rows = q.shape[0], J.shape[0]
    error = np.empty(rows)
    for i in range(3):
        error[i] = target_position[i] - tcp_position[i]
    rotation_log(matmul(target_rotation, tcp_rotation.T), error[3:])  # world-frame rotation error
    report[POSITION_ERROR] = math.sqrt(error[0] ** 2 + error[1] ** 2 + error[2] ** 2)
    report[ORIENTATION_ERROR] = math.sqrt(error[3] ** 2 + error[4] ** 2 + error[5] ** 2)
    # JᵀJ = V diag(σ²) Vᵀ: the damped pseudo-inverse is V diag(1 / (σ² + λ²)) Vᵀ Jᵀ, and V's last
    # column spans the null space of J.
    V = eigenvectors
    sigma_sq = symmetric_eigen(matmul(J.T, J), V)
    cond = condition_from_eigen(sigma_sq, rows)
    report[CONDITION] = cond
    task = np.empty(rows)
    for i in range(rows):
        task[i] = gains[GAIN] * error[i] + gains[PERIOD] * target_twist[i]
    along = matvec(V.T, matvec(J.T, task))  # the task along each right singular vector
    posture = 0.0  # the pull to the home posture along the null-space vector
    for j in range(n):
        posture += V[j, rows] * (limits[HOME, j] - q[j])
    for k in range(rows):
        along[k] /= sigma_sq[k] + gains[DAMPING_SQ]
    along[rows] = gains[POSTURE_GAIN] * posture
    dq = matvec(V, along)

    flags = 0
    scale = step_scale(J, dq, limits, gains)
    if scale < 1.0:
        flags |= LIMITED
        for j in range(n):
            dq[j] *= scale
    # Near a limit a joint may only move as fast as it can still stop before it. (Far from every
    # limit the step caps are the tighter bound: nothing to check.)
    near_limit = False
    for j in range(n):
        near_limit |= q[j] <= limits[FREE_LOWER, j] or q[j] >= limits[FREE_UPPER, j]
    up, down = np.empty(n), np.empty(n)
    if near_limit:
        blocked = np.zeros(n, dtype=np.bool_)
        for j in range(n):
            up[j] = braking_step(limits[UPPER, j] - q[j], limits[ACCEL_STEP, j])
            down[j] = -braking_step(q[j] - limits[LOWER, j], limits[ACCEL_STEP, j])
            blocked[j] = dq[j] > up[j] or dq[j] < down[j]
        if np.any(blocked):
            flags |= JOINT_LIMIT | LIMITED
            dq = resolve_blocked(
                J, scale * task, np.minimum(np.maximum(dq, down), up), blocked, gains[DAMPING_SQ]
            )
            dq *= step_scale(J, dq, limits, gains)

    if cond > gains[SLOWDOWN_COND]:
        slowdown, halt = gains[SLOWDOWN_COND], gains[HALT_COND]
        J_after = np.empty_like(J)
        chain_kinematics(q + dq, rotations, translations, J_after, np.empty(3), np.empty((3, 3)))
        cond_after = condition_number(J_after, V)
        scale = 1.0
        if cond_after >= halt and cond_after > cond:
            scale = 0.0
        elif cond_after > cond:  # moving towards the singularity: slow down
            scale = (halt - cond) / (halt - slowdown)
        flags |= SINGULARITY_HALT if scale == 0.0 else SINGULARITY_SLOWDOWN
        if scale < 1.0:
            flags |= LIMITED
            dq *= scale

    ratio = 0.0
    for j in range(n):
        ratio = max(ratio, abs((dq[j] - previous_dq[j]) * limits[INV_ACCEL_STEP, j]))
    finite = True
    for j in range(n):
        if ratio > 1.0:  # joint accelerations beyond what the drives can follow
            dq[j] = previous_dq[j] + (dq[j] - previous_dq[j]) / ratio
        if near_limit:
            dq[j] = min(max(dq[j], down[j]), up[j])  # the joint limits win over smoothness
        finite &= math.isfinite(dq[j])
    if not finite:  # the governor passes finite targets only; never command this
        dq[:] = 0.0
        flags |= NOT_FINITE | LIMITED
    for j in range(n):
        previous_dq[j] = dq[j]
        q_next[j] = q[j] + dq[j]
    chain_kinematics(q_next, rotations, translations, J, tcp_position, tcp_rotation)
    return flags
