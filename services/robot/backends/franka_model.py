"""The kinematic and inertial model of a Franka arm, from what the robot itself reports.

libfranka gives the arm's own URDF (``franky.Robot.model_urdf``: the FR3's description, from the
robot) and, in every robot state, the flange-to-TCP transform ``F_T_EE`` (the end effector set in
Desk, the Franka Hand by default: 0.1034 m along the flange's z, turned -45° about it) and the
end effector's mass, centre of mass and inertia. The IK runs on that model, so it is the arm's
own, not the Panda's of example-robot-data; the inverse-dynamics feedforward uses its inertias.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from common import panda

#: The last link of a Franka arm's URDF, the flange (libfranka's "F" frame).
FLANGE_FRAME = "link8"


def arm_model(
    urdf: str,
    f_t_ee: np.ndarray,
    ee_mass_kg: float = 0.0,
    f_x_cee_m=(0.0, 0.0, 0.0),
    ee_inertia_kgm2: np.ndarray | None = None,
) -> pin.Model:
    """Arm-only Pinocchio model (nq = 7) with a ``tcp`` frame at flange · ``f_t_ee`` (4×4) and the
    end effector's inertia (mass [kg], centre of mass and 3×3 inertia [kg m²] in the flange frame)
    added to the last link.

    Joints other than the arm's seven revolute ones (fingers, if a description has them) are locked
    at zero: the gripper is commanded on its own.
    """
    full = pin.buildModelFromXML(urdf)
    extra = [j for j in range(1, full.njoints) if full.joints[j].nq and j > 7]
    model = pin.buildReducedModel(full, extra, pin.neutral(full)) if extra else full
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    if ee_mass_kg > 0:
        inertia = pin.Inertia(
            ee_mass_kg, np.asarray(f_x_cee_m, dtype=float), np.asarray(ee_inertia_kgm2, dtype=float)
        )
        model.inertias[flange.parentJoint] += flange.placement.act(inertia)
    tcp = flange.placement * pin.SE3(np.asarray(f_t_ee, dtype=float))
    model.addFrame(
        pin.Frame(
            panda.TCP_FRAME,
            flange.parentJoint,
            model.getFrameId(FLANGE_FRAME),
            tcp,
            pin.FrameType.OP_FRAME,
        )
    )
    return model
