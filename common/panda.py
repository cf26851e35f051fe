"""The Franka Panda, described once: Pinocchio (kinematics, gravity) and MuJoCo (physics).

Both models come from the same URDF of the ``example-robot-data`` package, so their kinematics
agree (tests check 1e-6 m). Frames: the base frame Σ_MB is ``panda_link0`` (x forward, y left,
z up, origin on the floor at the robot's base). The tool centre point ``tcp`` lies between the
fingertips, :data:`TCP_OFFSET_M` along ``panda_hand``'s z axis; it is a Pinocchio frame and a
MuJoCo site of the same name.

MuJoCo needs a few things the URDF does not say: STL collision meshes instead of the DAE visual
meshes, actuators (arm: torque motors limited to the Panda's joint torques; gripper: one
position servo on the finger width with a bounded force), a 1 ms timestep, a floor and a light.
Task scenes (table, cubes, obstacles) are functions ``scene(spec: mujoco.MjSpec)`` passed to
:func:`build_spec` / :func:`load_mujoco`; they add bodies to ``spec.worldbody``.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import re
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
HAND_FRAME = "panda_hand"
TCP_FRAME = "tcp"
#: TCP along panda_hand's z axis [m] (Franka's default end-effector frame, between the fingertips).
TCP_OFFSET_M = 0.1034
#: Home / "ready" pose of the arm [rad] (Franka's and MoveIt's "ready").
HOME_Q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
#: Opening of each finger when the gripper is open [m]; the gripper width is twice this.
FINGER_OPEN_M = 0.04
GRIPPER_MAX_WIDTH_M = 2 * FINGER_OPEN_M
#: Default grasp force bound [N] (Franka Hand: 70 N continuous).
GRIPPER_FORCE_LIMIT_N = 70.0
#: Gripper servo stiffness [N/m] and damping [N s/m] on the width: the force saturates at the
#: bound within 35 mm of squeeze; the damping is about critical for the fingers.
GRIPPER_KP_N_PER_M = 2000.0
GRIPPER_KV_NS_PER_M = 40.0
#: Reflected drive inertia of each finger [kg]; the bare 15 g fingers make contacts so soft
#: that a 70 N grasp would sink 6 mm into an object (1 mm with this).
FINGER_ARMATURE_KG = 0.1
#: Reflected rotor inertia added to each arm joint in MuJoCo [kg m^2] (as MuJoCo Menagerie's
#: Panda); without it the light wrist links make a 1 kHz explicit joint PD stiff to integrate.
ARM_ARMATURE_KGM2 = 0.1
TIMESTEP_S = 0.001
GRIPPER_ACTUATOR = "gripper"
GRIPPER_TENDON = "gripper_width"
HOME_KEY = "home"

SceneFn = Callable[[mujoco.MjSpec], None]

# Bumped when the generated URDF changes, so stale cache files are not reused.
_GENERATOR_VERSION = 1
_PACKAGE_MESH = re.compile(
    r"package://example-robot-data/robots/panda_description/meshes/(?:visual|collision)/(\w+)\.(?:dae|stl)"
)


# -- files -----------------------------------------------------------------------------------
def description_dir() -> Path:
    """``robots/panda_description`` of the installed example-robot-data (a cmeel package)."""
    dist = importlib.metadata.distribution("example-robot-data")
    path = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots/panda_description"))
    if not path.is_dir():
        raise FileNotFoundError(f"example-robot-data has no Panda description at {path}")
    return path


def urdf_path() -> Path:
    return description_dir() / "urdf" / "panda.urdf"


def cache_dir() -> Path:
    """Per-user directory for generated model files."""
    path = Path(tempfile.gettempdir()) / f"armband-teleop-{os.getuid()}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _cached_urdf(name: str, rewrite) -> Path:
    """``rewrite(source_text) -> text``, written once per source content into the cache dir."""
    source = urdf_path().read_text()
    text = rewrite(source)
    digest = hashlib.sha256(f"{_GENERATOR_VERSION}\n{text}".encode()).hexdigest()[:16]
    out = cache_dir() / f"panda_{name}_{digest}.urdf"
    if not out.exists():
        tmp = out.with_suffix(f".{os.getpid()}.tmp")  # several processes may build it at once
        tmp.write_text(text)
        os.replace(tmp, out)
    return out


def mujoco_urdf_path() -> Path:
    """The Panda URDF rewritten for MuJoCo's importer (cached, keyed by the source's content).

    Mesh references point at the STL collision meshes (MuJoCo cannot read DAE) and a
    ``<mujoco><compiler .../></mujoco>`` element tells MuJoCo where they are, to keep the visual
    geoms and not to fuse fixed links (``panda_hand`` must stay a body to carry the tcp site).
    """
    meshdir = description_dir() / "meshes" / "collision"

    def rewrite(source: str) -> str:
        text = _PACKAGE_MESH.sub(r"\1.stl", source)
        compiler = (
            f'<mujoco><compiler meshdir="{meshdir}" '
            'discardvisual="false" fusestatic="false"/></mujoco>'
        )
        text, n = re.subn(r"(<robot\b[^>]*>)", rf"\1\n    {compiler}", text, count=1)
        if n != 1:
            raise ValueError(f"{urdf_path()}: no <robot> element")
        return text

    return _cached_urdf("mujoco", rewrite)


def viewer_urdf_path() -> Path:
    """The Panda URDF with every mesh an absolute path to its STL collision mesh, for rerun
    (its importer resolves ``package://`` only through
    ROS environment variables, and reads no DAE)."""
    meshdir = description_dir() / "meshes" / "collision"
    return _cached_urdf("viewer", lambda source: _PACKAGE_MESH.sub(rf"{meshdir}/\1.stl", source))


# -- Pinocchio -------------------------------------------------------------------------------
def load_pinocchio() -> pin.Model:
    """Full model (7 arm joints + 2 fingers, nq = 9) with the ``tcp`` frame added."""
    model = pin.buildModelFromUrdf(str(urdf_path()))
    hand = model.getFrameId(HAND_FRAME)
    hand_frame = model.frames[hand]
    placement = hand_frame.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, TCP_OFFSET_M]))
    model.addFrame(
        pin.Frame(TCP_FRAME, hand_frame.parentJoint, hand, placement, pin.FrameType.OP_FRAME)
    )
    for names, armature in ((ARM_JOINTS, ARM_ARMATURE_KGM2), (FINGER_JOINTS, FINGER_ARMATURE_KG)):
        for name in names:  # as in MuJoCo, so both models have the same dynamics
            model.armature[model.joints[model.getJointId(name)].idx_v] = armature
    return model


def load_pinocchio_arm(finger_opening_m: float = FINGER_OPEN_M) -> pin.Model:
    """Arm-only model (nq = 7, fingers locked at ``finger_opening_m``), for IK."""
    full = load_pinocchio()
    q_ref = pin.neutral(full)
    for name in FINGER_JOINTS:
        q_ref[full.joints[full.getJointId(name)].idx_q] = finger_opening_m
    return pin.buildReducedModel(full, [full.getJointId(n) for n in FINGER_JOINTS], q_ref)


def full_configuration(q_arm, finger_opening_m: float = FINGER_OPEN_M) -> np.ndarray:
    """9-vector (arm + both fingers) of the full models, from the 7 arm joints."""
    return np.concatenate([np.asarray(q_arm, dtype=float), [finger_opening_m, finger_opening_m]])


@functools.lru_cache(maxsize=1)
def _polyline_model() -> tuple[pin.Model, pin.Data, list[int]]:
    model = load_pinocchio_arm()
    names = ["panda_link0", *(f"panda_link{i}" for i in range(1, 8)), HAND_FRAME, TCP_FRAME]
    return model, model.createData(), [model.getFrameId(n) for n in names]


def joint_polyline(q_arm) -> np.ndarray:
    """Origins of link0..link7, the hand and the tcp for 7 arm joints [m, base frame], (10, 3).

    For drawing a stick-figure arm (viewer); not thread-safe (one shared Data).
    """
    model, data, frames = _polyline_model()
    pin.framesForwardKinematics(model, data, np.asarray(q_arm, dtype=float))
    return np.array([data.oMf[f].translation for f in frames])


# -- MuJoCo ----------------------------------------------------------------------------------
def add_floor_and_light(spec: mujoco.MjSpec) -> None:
    """A checkered floor at z = 0 and an overhead light."""
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.25, 0.27, 0.30],
        rgb2=[0.35, 0.37, 0.40],
        width=512,
        height=512,
    )
    spec.add_material(name="grid", texrepeat=[8, 8], reflectance=0.1).textures[
        mujoco.mjtTextureRole.mjTEXROLE_RGB
    ] = "grid"
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05], material="grid"
    )
    spec.worldbody.add_light(name="top", pos=[0, 0, 3], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])


def _add_arm_actuators(spec: mujoco.MjSpec, effort_limits_nm: Iterable[float]) -> None:
    for name, effort in zip(ARM_JOINTS, effort_limits_nm):
        joint = spec.joint(name)
        joint.armature = ARM_ARMATURE_KGM2
        act = spec.add_actuator(
            name=f"{name}_torque", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        act.set_to_motor()
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-effort, effort]


def _add_gripper(spec: mujoco.MjSpec) -> None:
    """Fingers coupled like the URDF's mimic joint, driven as one width with bounded force."""
    tendon = spec.add_tendon(name=GRIPPER_TENDON)
    for name in FINGER_JOINTS:
        spec.joint(name).armature = FINGER_ARMATURE_KG
        tendon.wrap_joint(name, 1.0)  # tendon length = finger1 + finger2 = gripper width [m]
    spec.add_equality(
        name="finger_mimic",
        type=mujoco.mjtEq.mjEQ_JOINT,
        name1=FINGER_JOINTS[1],
        name2=FINGER_JOINTS[0],
        objtype=mujoco.mjtObj.mjOBJ_JOINT,
        data=[0, 1, 0, 0, 0] + [0] * 7,
    )
    act = spec.add_actuator(
        name=GRIPPER_ACTUATOR, target=GRIPPER_TENDON, trntype=mujoco.mjtTrn.mjTRN_TENDON
    )
    act.set_to_position(kp=GRIPPER_KP_N_PER_M, kv=GRIPPER_KV_NS_PER_M)
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.ctrlrange = [0.0, GRIPPER_MAX_WIDTH_M]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-GRIPPER_FORCE_LIMIT_N, GRIPPER_FORCE_LIMIT_N]


def build_spec(scene: SceneFn | None = None) -> mujoco.MjSpec:
    """The Panda on a floor, actuated, 1 ms timestep, with a ``home`` keyframe; then ``scene``."""
    spec = mujoco.MjSpec.from_file(str(mujoco_urdf_path()))
    spec.option.timestep = TIMESTEP_S
    # implicitfast integrates joint and actuator damping implicitly (the gripper servo's kv).
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    effort = load_pinocchio().effortLimit[:7]
    _add_arm_actuators(spec, effort)
    _add_gripper(spec)
    spec.body(HAND_FRAME).add_site(
        name=TCP_FRAME, pos=[0, 0, TCP_OFFSET_M], size=[0.005, 0, 0], rgba=[1, 0.2, 0.2, 1]
    )
    # panda_link8 has no geom, so link7 and the hand are not parent and child: exclude them
    # explicitly, as MuJoCo does for every other pair of adjacent links.
    spec.add_exclude(bodyname1="panda_link7", bodyname2=HAND_FRAME)
    add_floor_and_light(spec)
    if scene is not None:
        scene(spec)
    spec.add_key(
        name=HOME_KEY,
        qpos=list(full_configuration(HOME_Q)),
        ctrl=[0.0] * len(ARM_JOINTS) + [GRIPPER_MAX_WIDTH_M],
    )
    return spec


def load_mujoco(scene: SceneFn | None = None) -> mujoco.MjModel:
    """Compiled MuJoCo model of :func:`build_spec`."""
    return build_spec(scene).compile()
