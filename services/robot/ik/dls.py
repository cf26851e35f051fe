"""Differential inverse kinematics of the Panda: one damped-least-squares iteration per tick.

The step is bounded, in this order, by

1. per-joint step caps (velocity limits × dt) and the TCP step (EE speed limits × dt), scaling
   the whole step so its direction is kept,
2. the joint position limits shrunk by a margin: a joint may approach its bound only as fast
   as it can still stop there (at its acceleration limit); a joint that would go faster is held
   to that and the other joints re-solve for the rest of the step,
3. the distance to a singularity, measured by the condition number κ of the 6×7 TCP Jacobian
   (MoveIt Servo's measure): above ``singularity_slowdown_cond`` a step that increases κ is
   scaled down linearly towards zero at ``singularity_halt_cond``, and a step that would reach
   ``singularity_halt_cond`` is not taken (halt); steps that decrease κ are never slowed, so the
   arm can always back out,
4. joint acceleration limits: the step differs from the previous one by at most a·dt² per joint
   (the direction of that change is kept), so the torque controller can follow the command;
   the joint position bounds of 2. still win.

A posture task pulls towards the home configuration in the exact null space of the Jacobian
(the 7th right singular vector), which keeps the redundant elbow away from joint limits without
moving the TCP.

The arithmetic of a step, the TCP kinematics included, runs compiled in
:mod:`services.robot.dls_kernel` (why: there); the chain, limits and kinematics are
:class:`services.robot.ik.base.DifferentialIk`'s.
"""

from __future__ import annotations

import numpy as np

from services.robot import dls_kernel as kernel
from services.robot.ik.base import DifferentialIk, IkStep, status_of


class DlsIk(DifferentialIk):
    """Damped-least-squares IK iteration, compiled (the reference the QP IK is measured against)."""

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
        q_next = np.empty(7)
        flags = kernel.ik_step(
            q,
            self.J,
            self.tcp_position,
            self.tcp_rotation,
            target_position,
            target_rotation,
            self._zero_twist if target_twist is None else target_twist,
            self._limits,
            self._gains,
            self._rotations,
            self._translations,
            self._dq,
            self._eigenvectors,
            q_next,
            self._report,
        )
        cond, position_error, orientation_error = self._report.tolist()
        return IkStep(
            q_next,
            cond,
            status_of(flags),
            bool(flags & kernel.LIMITED),
            position_error,
            orientation_error,
        )
