"""The QP IK's tick, compiled (numba): the problem, its solution (:mod:`.box_qp`), the result.

Why compiled: as :mod:`services.robot.dls_kernel` says, a tick's IK written as dozens of NumPy
and Pinocchio calls costs several times its arithmetic when paced at 1 kHz; here a tick is one
call into machine code. Arrays are float64; lengths in m, angles in rad, Σ_MB, steps per tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.robot import dls_kernel as kernel
from services.robot.dls_kernel import ARRAY3, MATRIX, VECTOR, signatures
from services.robot.ik.box_qp import solve_box_qp
from services.robot.ik.limits import joint_box
from services.robot.ik.tasks import add_posture, add_rows

#: entries of the ``weights`` array
POSITION_WEIGHT, ORIENTATION_WEIGHT, POSTURE_WEIGHT = range(3)
#: ``report`` entries after dls_kernel's CONDITION, POSITION_ERROR, ORIENTATION_ERROR
POSITION_CONDITION = 3


@njit(cache=True)
def _capped(v, first, cap):
    """v[first:first+3] scaled to norm <= cap (in place)."""
    norm = math.sqrt(v[first] ** 2 + v[first + 1] ** 2 + v[first + 2] ** 2)
    if norm > cap:
        for i in range(first, first + 3):
            v[i] *= cap / norm


@njit(cache=True)
def qp_problem(
    q,
    J,
    tcp_position,
    tcp_rotation,
    target_position,
    target_rotation,
    target_twist,
    limits,
    gains,
    weights,
    previous_dq,
    eigenvectors,
    H,
    f,
    lower,
    upper,
    report,
):
    """Fill the QP ½·Δqᵀ·H·Δq + fᵀ·Δq, lower <= Δq <= upper of a tick; returns the mask of joints
    whose bound is a position limit's braking (:func:`joint_box`). ``report`` gets κ of J and of
    its linear rows, and the pose error before the step."""
    error = np.empty(6)
    for i in range(3):
        error[i] = target_position[i] - tcp_position[i]
    kernel.rotation_log(kernel.matmul(target_rotation, tcp_rotation.T), error[3:])
    report[kernel.POSITION_ERROR] = math.sqrt(error[0] ** 2 + error[1] ** 2 + error[2] ** 2)
    report[kernel.ORIENTATION_ERROR] = math.sqrt(error[3] ** 2 + error[4] ** 2 + error[5] ** 2)
    report[kernel.CONDITION] = kernel.condition_from_eigen(
        kernel.symmetric_eigen(kernel.matmul(J.T, J), eigenvectors), 6
    )
    Jp = J[:3]  # κ of the linear rows from the eigenvalues of J_p·J_pᵀ (3×3)
    report[POSITION_CONDITION] = kernel.condition_from_eigen(
        kernel.symmetric_eigen(kernel.matmul(Jp, Jp.T), np.eye(3)), 3
    )
    task = np.empty(6)
    for i in range(6):
        task[i] = gains[kernel.GAIN] * error[i] + gains[kernel.PERIOD] * target_twist[i]
    _capped(task, 0, gains[kernel.MAX_TCP_STEP])
    _capped(task, 3, gains[kernel.MAX_TCP_ROTATION])
    H[:] = 0.0
    f[:] = 0.0
    for i in range(q.shape[0]):
        H[i, i] = gains[kernel.DAMPING_SQ]
    add_rows(H, f, J, 0, 3, task[:3], weights[POSITION_WEIGHT])
    add_rows(H, f, J, 3, 3, task[3:], weights[ORIENTATION_WEIGHT])
    add_posture(H, f, q, limits[kernel.HOME], gains[kernel.POSTURE_GAIN], weights[POSTURE_WEIGHT])
    return joint_box(q, previous_dq, limits, lower, upper)


@njit(cache=True)
def qp_result(
    q,
    dq,
    braking,
    J,
    lower,
    upper,
    limits,
    gains,
    report,
    rotations,
    translations,
    previous_dq,
    q_next,
    tcp_position,
    tcp_rotation,
):
    """Apply the solver's step ``dq``: status bits (dls_kernel's), ``q_next``, the step remembered
    in ``previous_dq``, and the kinematics of ``q_next`` into ``J`` / ``tcp_*``."""
    flags = 0
    finite = True
    for j in range(q.shape[0]):
        finite &= math.isfinite(dq[j])
    if not finite:
        dq[:] = 0.0
        flags |= kernel.NOT_FINITE | kernel.LIMITED
    for j in range(q.shape[0]):
        dq[j] = min(max(dq[j], lower[j]), upper[j])  # the solver's tolerance, not beyond the box
        at_bound = dq[j] >= upper[j] - 1e-12 or dq[j] <= lower[j] + 1e-12
        if at_bound and braking & (1 << j):
            flags |= kernel.JOINT_LIMIT | kernel.LIMITED
    if report[kernel.CONDITION] > gains[kernel.SLOWDOWN_COND]:
        flags |= kernel.SINGULARITY_SLOWDOWN
    if report[POSITION_CONDITION] > gains[kernel.HALT_COND]:
        flags |= kernel.SINGULARITY_HALT | kernel.LIMITED
    for j in range(q.shape[0]):
        previous_dq[j] = dq[j]
        q_next[j] = q[j] + dq[j]
    kernel.chain_kinematics(q_next, rotations, translations, J, tcp_position, tcp_rotation)
    return flags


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
        VECTOR,
        VECTOR,
        MATRIX,
        ARRAY3,
        MATRIX,
        "int8[::1]",
        VECTOR,
        VECTOR,
    ),
    cache=True,
)
def qp_step(
    q,
    J,
    tcp_position,
    tcp_rotation,
    target_position,
    target_rotation,
    target_twist,
    limits,
    gains,
    weights,
    previous_dq,
    eigenvectors,
    rotations,
    translations,
    at_bound,
    q_next,
    report,
):
    """One QP IK step from ``q`` (whose kinematics are ``J``, ``tcp_*``): the problem, solved warm
    from the last step (``previous_dq``, ``at_bound``: its active set), the result into ``q_next``
    and the kinematics of ``q_next`` into ``J`` / ``tcp_*``; returns dls_kernel's status bits."""
    n = q.shape[0]
    H, f, lower, upper = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n)
    braking = qp_problem(
        q,
        J,
        tcp_position,
        tcp_rotation,
        target_position,
        target_rotation,
        target_twist,
        limits,
        gains,
        weights,
        previous_dq,
        eigenvectors,
        H,
        f,
        lower,
        upper,
        report,
    )
    dq = previous_dq.copy()
    if solve_box_qp(H, f, lower, upper, dq, at_bound) < 0:
        dq[:] = np.nan  # not converged (not seen): hold, as for a non-finite step
    return qp_result(
        q,
        dq,
        braking,
        J,
        lower,
        upper,
        limits,
        gains,
        report,
        rotations,
        translations,
        previous_dq,
        q_next,
        tcp_position,
        tcp_rotation,
    )
