"""Differential IK as a quadratic program: the redundancy is used before it is needed.

Each tick solves, for the joint step Δq [rad],

    min  Σ_tasks ½·w·|A·Δq − b|² + ½·λ²·|Δq|²      subject to   lower <= Δq <= upper

with the tasks of :mod:`.tasks` (TCP position first, orientation weighted below it, the posture
towards home in the soft null space) and the joint position, velocity and acceleration limits of
:mod:`.limits` as constraints, so the QP spreads the motion over the seven joints within their
limits where the DLS step first moves and then clips. λ is ``ik_damping`` (the DLS step is this
problem unconstrained with equal weights). The solver is a compiled active set for box constraints
(:mod:`.box_qp`, held to DAQP's solutions by the tests), inside the tick's one compiled call.

Statuses: JOINT_LIMIT when a joint's step rests on its braking bound before a position limit;
SINGULARITY_SLOWDOWN when κ of the 6×7 Jacobian exceeds ``singularity_slowdown_cond`` (the
damping, not a scale, slows the ill-conditioned directions: orientation first, its weight being
lower); SINGULARITY_HALT when κ of its linear rows exceeds ``singularity_halt_cond`` (the position
task itself is near singular: the damping holds the TCP in that direction). Joint speeds stay
within the box in every case.

Why not pin-pink: its ``solve_ik`` over the same Panda took p50 305 µs, p99 2.6 ms per tick with
DAQP (630 µs / 2.9 ms with ProxQP) on this 2-core VM (2026-12-18, back to back, a busy host),
beyond a 1 ms tick that also steps the physics. DAQP called directly on this problem: 5 µs back to
back, but the step around it cost p50 42-49 µs, p99 120-200 paced at 1 kHz (:mod:`.box_qp`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.robot import dls_kernel as kernel
from services.robot.ik import qp_kernel
from services.robot.ik.base import DifferentialIk, IkStep, status_of
from services.robot.ik.tasks import OrientationTask, PositionTask, PostureTask
from services.robot.params import RobotParams


class QpIk(DifferentialIk):
    """QP differential IK step on an arm-only Pinocchio model (nq = 7)."""

    def __init__(self, model: pin.Model, params: RobotParams):
        self.tasks = (
            PositionTask(),
            OrientationTask(params.qp_orientation_weight),
            PostureTask(params.qp_posture_weight, params.posture_gain_per_s),
        )
        self._weights = np.array([t.weight for t in self.tasks])  # qp_kernel.POSITION_WEIGHT ...
        self._at_bound = np.zeros(7, dtype=np.int8)  # the last solution's active set (box_qp)
        self._qp_report = np.empty(4)
        super().__init__(model, params)

    def stop(self) -> None:
        super().stop()
        self._at_bound[:] = 0

    def step(
        self,
        q: np.ndarray,
        target_position: np.ndarray,
        target_rotation: np.ndarray,
        target_twist: np.ndarray | None = None,
        kinematics_of_q: bool = False,
    ) -> IkStep:
        """See :meth:`DifferentialIk.step`."""
        if not kinematics_of_q:
            self.update_kinematics(q)
        report = self._qp_report
        q_next = np.empty(7)
        flags = qp_kernel.qp_step(
            q,
            self.J,
            self.tcp_position,
            self.tcp_rotation,
            target_position,
            target_rotation,
            self._zero_twist if target_twist is None else target_twist,
            self._limits,
            self._gains,
            self._weights,
            self._dq,
            self._eigenvectors,
            self._rotations,
            self._translations,
            self._at_bound,
            q_next,
            report,
        )
        return IkStep(
            q_next,
            float(report[kernel.CONDITION]),
            status_of(flags),
            bool(flags & kernel.LIMITED),
            float(report[kernel.POSITION_ERROR]),
            float(report[kernel.ORIENTATION_ERROR]),
        )
