"""Joint-space PD with gravity compensation and inverse-dynamics feedforward.

τ = Kp (q_cmd − q) + Kd (q̇_cmd − q̇) + RNEA(q, q̇, q̈_cmd), clipped to the Panda's joint torque
limits [Nm]. RNEA (Pinocchio, same URDF, measured finger positions) is the gravity compensation
g(q) plus the torques that produce the commanded acceleration: at rest it is exactly g(q).
Without the acceleration term the PD lags the commanded motion and overshoots a stop by about
a centimetre at the speed limit, e.g. through the workspace box; the IK keeps q̈_cmd bounded
(joint acceleration limits), so the feedforward is smooth.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from services.robot.params import RobotParams


class JointPdController:
    """PD + feedforward on the 7 arm joints of a full (nq = 9) Pinocchio model."""

    def __init__(self, model: pin.Model, params: RobotParams):
        self.model = model
        self.data = model.createData()
        self.kp = np.array(params.pd_kp_nm_per_rad, dtype=float)
        self.kd = np.array(params.pd_kd_nms_per_rad, dtype=float)
        self.effort_limits = np.array(model.effortLimit[:7])
        self._v = np.zeros(model.nv)
        self._a = np.zeros(model.nv)

    def gravity(self, q_full: np.ndarray) -> np.ndarray:
        """Gravity torques of the arm joints [Nm] at the full configuration (arm + fingers)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q_full)[:7]

    def torque(
        self,
        q_full: np.ndarray,
        dq_arm: np.ndarray,
        q_cmd: np.ndarray,
        dq_cmd: np.ndarray,
        ddq_cmd: np.ndarray,
    ) -> np.ndarray:
        """Arm torques [Nm] for measured (q_full, dq_arm) and commanded (q_cmd, dq_cmd, ddq_cmd)."""
        self._v[:7] = dq_arm
        self._a[:7] = ddq_cmd
        feedforward = pin.rnea(self.model, self.data, q_full, self._v, self._a)[:7]
        tau = self.kp * (q_cmd - q_full[:7]) + self.kd * (dq_cmd - dq_arm) + feedforward
        return np.minimum(np.maximum(tau, -self.effort_limits), self.effort_limits)
