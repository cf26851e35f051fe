"""The shared Panda description (common/panda.py): one URDF, two models that agree."""

import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from common import panda
from services.robot.params import RobotParams


@pytest.fixture(scope="module")
def models():
    return panda.load_pinocchio(), panda.load_mujoco()


def test_pinocchio_and_mujoco_forward_kinematics_agree_on_100_random_configurations(models):
    pmodel, mmodel = models
    pdata, mdata = pmodel.createData(), mujoco.MjData(mmodel)
    qpos_idx = [mmodel.joint(n).qposadr[0] for n in (*panda.ARM_JOINTS, *panda.FINGER_JOINTS)]
    tcp_site, hand_body = mmodel.site(panda.TCP_FRAME).id, mmodel.body(panda.HAND_FRAME).id
    tcp_frame, hand_frame = pmodel.getFrameId(panda.TCP_FRAME), pmodel.getFrameId(panda.HAND_FRAME)
    rng = np.random.default_rng(42)
    for _ in range(100):
        q = rng.uniform(pmodel.lowerPositionLimit, pmodel.upperPositionLimit)
        mdata.qpos[qpos_idx] = q
        mujoco.mj_kinematics(mmodel, mdata)
        pin.framesForwardKinematics(pmodel, pdata, q)
        np.testing.assert_allclose(
            pdata.oMf[tcp_frame].translation, mdata.site_xpos[tcp_site], atol=1e-6
        )
        np.testing.assert_allclose(
            pdata.oMf[hand_frame].translation, mdata.xpos[hand_body], atol=1e-6
        )
        np.testing.assert_allclose(
            pdata.oMf[tcp_frame].rotation, mdata.site_xmat[tcp_site].reshape(3, 3), atol=1e-6
        )
        np.testing.assert_allclose(
            pdata.oMf[hand_frame].rotation, mdata.xmat[hand_body].reshape(3, 3), atol=1e-6
        )


def test_tcp_is_the_urdf_hand_tcp_between_the_fingertips(models):
    pmodel, _ = models
    data = pmodel.createData()
    pin.framesForwardKinematics(pmodel, data, panda.full_configuration(panda.HOME_Q))
    hand = data.oMf[pmodel.getFrameId(panda.HAND_FRAME)]
    tcp = data.oMf[pmodel.getFrameId(panda.TCP_FRAME)]
    np.testing.assert_allclose(hand.actInv(tcp).translation, [0, 0, panda.TCP_OFFSET_M], atol=1e-12)
    urdf_tcp = data.oMf[pmodel.getFrameId("panda_hand_tcp")]
    np.testing.assert_allclose(tcp.translation, urdf_tcp.translation, atol=1e-12)


def test_pinocchio_models_have_the_panda_joints():
    full, arm = panda.load_pinocchio(), panda.load_pinocchio_arm()
    assert full.nq == 9 and arm.nq == 7
    assert [arm.names[i] for i in range(1, arm.njoints)] == list(panda.ARM_JOINTS)
    assert np.all(panda.HOME_Q > arm.lowerPositionLimit) and np.all(
        panda.HOME_Q < arm.upperPositionLimit
    )


def test_mujoco_model_is_actuated_by_torque_limited_motors_and_a_force_limited_gripper(models):
    pmodel, m = models
    assert m.opt.timestep == pytest.approx(0.001)
    assert m.nu == 8
    for i, name in enumerate(panda.ARM_JOINTS):
        act = m.actuator(f"{name}_torque")
        assert m.actuator_trnid[act.id, 0] == m.joint(name).id
        assert m.actuator_ctrlrange[act.id, 1] == pytest.approx(pmodel.effortLimit[i])
    assert list(m.actuator_ctrlrange[:7, 1]) == [87, 87, 87, 87, 12, 12, 12]
    grip = m.actuator(panda.GRIPPER_ACTUATOR).id
    assert (
        m.actuator_forcelimited[grip]
        and m.actuator_forcerange[grip, 1] == panda.GRIPPER_FORCE_LIMIT_N
    )
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, m.key(panda.HOME_KEY).id)
    mujoco.mj_forward(m, data)
    assert data.ncon == 0, "no contact at home (self-collision filters)"
    tcp_site = data.site_xpos[m.site(panda.TCP_FRAME).id]
    np.testing.assert_allclose(tcp_site, panda.joint_polyline(panda.HOME_Q)[-1], atol=1e-9)


def test_scene_functions_add_bodies_and_the_home_key_still_works():
    def cube_scene(spec):
        body = spec.worldbody.add_body(name="cube", pos=[0.5, 0.0, 0.02])
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02] * 3, mass=0.1)

    m = panda.load_mujoco(cube_scene)
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, m.key(panda.HOME_KEY).id)
    mujoco.mj_forward(m, data)
    assert m.nq == 9 + 7
    np.testing.assert_allclose(data.xpos[m.body("cube").id], [0.5, 0.0, 0.02])
    np.testing.assert_allclose(data.qpos[:7], panda.HOME_Q)


def test_generated_urdf_is_cached():
    first = panda.mujoco_urdf_path()
    mtime = first.stat().st_mtime_ns
    assert panda.mujoco_urdf_path() == first and first.stat().st_mtime_ns == mtime
    text = first.read_text()
    assert "package://" not in text and ".dae" not in text and "<mujoco>" in text


def test_params_load_from_json_and_yaml_and_reject_bad_values(tmp_path):
    (tmp_path / "p.json").write_text(json.dumps({"ee_speed_limit_m_s": 0.5}))
    (tmp_path / "p.yaml").write_text("stale_timeout_s: 0.2\nworkspace_min_m: [0.1, -0.3, 0.0]\n")
    assert RobotParams.from_file(tmp_path / "p.json").ee_speed_limit_m_s == 0.5
    p = RobotParams.from_file(tmp_path / "p.yaml")
    assert (
        p.stale_timeout_s == 0.2
        and p.workspace_min_m == (0.1, -0.3, 0.0)
        and p.ee_speed_limit_m_s == 1.0
    )
    (tmp_path / "free.yaml").write_text(
        "control_phase_s: null\n"
    )  # no grid: the loop's own start phase
    assert RobotParams.from_file(tmp_path / "free.yaml").control_phase_s is None
    for bad in (
        {"ik_damping": -1},
        {"singularity_halt_cond": 10},
        {"no_such_param": 1},
        {"workspace_min_m": [1, 0, 0]},
        {"control_phase_s": 0.001},
        {"control_phase_s": -0.0001},
    ):
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        with pytest.raises(ValueError):
            RobotParams.from_file(tmp_path / "bad.json")
