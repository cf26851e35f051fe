"""Differential IK of the Panda: ``dls`` (the compiled damped-least-squares step, the reference)
or ``qp`` (a QP over the same kinematics with the joint limits as constraints), chosen by
``RobotParams.ik_solver`` (``--ik``)."""

from __future__ import annotations

import pinocchio as pin

from services.robot.ik.base import DifferentialIk, IkStep, UnreachablePose, revolute_chain
from services.robot.ik.dls import DlsIk
from services.robot.ik.qp import QpIk
from services.robot.params import RobotParams

__all__ = [
    "DifferentialIk",
    "DlsIk",
    "IkStep",
    "QpIk",
    "UnreachablePose",
    "make_ik",
    "revolute_chain",
]

SOLVERS = {"dls": DlsIk, "qp": QpIk}


def make_ik(model: pin.Model, params: RobotParams) -> DifferentialIk:
    """The IK ``params.ik_solver`` names."""
    return SOLVERS[params.ik_solver](model, params)
