"""The virtual operator: arm IK, shapes and the path CSV (pure logic)."""

import numpy as np
import pytest

from common.arm_model import ArmModel
from common.csv_table import CsvFormatError
from common.quaternion import IDENTITY, rotation_matrix
from sim.arm_ik import arm_orientations
from sim.paths import SHAPES, StrokePath, load_path_csv, min_jerk, shape_path
from sim.script import PATH_START_S
from sim.virtual import make_script

ARM = ArmModel()


def test_ik_frames_reference_pose_and_elbow_down():
    q_u, q_f = arm_orientations(ARM, [[0.55, 0.0, 0.0]])
    np.testing.assert_allclose(q_u[0], IDENTITY, atol=1e-9)
    np.testing.assert_allclose(q_f[0], IDENTITY, atol=1e-9)
    q_u, q_f = arm_orientations(ARM, [[0.40, 0.1, -0.05], [0.35, -0.1, 0.2]])
    for qu, qf, w in zip(q_u, q_f, [[0.40, 0.1, -0.05], [0.35, -0.1, 0.2]]):
        elbow = rotation_matrix(qu)[:, 0] * ARM.upper_arm_m
        u = np.array(w) / np.linalg.norm(w)
        below = elbow - np.dot(elbow, u) * u
        assert below[2] < 0  # the elbow hangs below the shoulder-wrist line
        # Both bands share the elbow's hinge axis (their y), normal to both segments.
        np.testing.assert_allclose(rotation_matrix(qu)[:, 1], rotation_matrix(qf)[:, 1], atol=1e-12)
    with pytest.raises(ValueError):
        arm_orientations(ARM, [[0.01, 0.0, 0.0]])


def test_beyond_reach_is_projected_onto_the_straight_arm():
    q_u, q_f = arm_orientations(ARM, [[0.0, 0.0, -0.60]])
    np.testing.assert_allclose(ARM.wrist_position(q_u[0], q_f[0]), (0, 0, -0.55), atol=1e-9)


@pytest.mark.parametrize("shape", SHAPES)
def test_shapes_have_the_stated_size_and_speed(shape):
    start, path = shape_path(shape)
    t = np.arange(0.0, path.duration_s + 1e-9, 0.002)
    p = path.displacement(t)
    extent = p.max(axis=0) - p.min(axis=0)
    assert extent[0] == 0.0  # frontal y-z plane
    assert abs(extent[1] - 0.30) < 0.005  # 0.30 m across (square side, circle diameter, star width)
    expected_height = {
        "square": 0.30,
        "circle": 0.30,
        "triangle": 0.30 * np.sqrt(3) / 2,
        "pentagram": 0.15 / np.cos(np.radians(18)) * (1 + np.cos(np.radians(36))),
    }[shape]
    assert abs(extent[2] - expected_height) < 0.005
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / 0.002
    mean_speed = speed.sum() * 0.002 / path.duration_s
    assert 0.09 < mean_speed < 0.15  # realistic drawing speed
    assert speed.max() < 0.30
    assert speed[0] < 1e-3 and speed[-1] < 1e-3  # starts and ends at rest
    np.testing.assert_allclose(p[-1], 0.0, atol=1e-9)  # closed: back at the start
    # The box's bottom centre sits under the start offset: the shape is centred on y = 0.
    box = p + start
    assert abs(box[:, 1].max() + box[:, 1].min()) < 0.005 and abs(box[:, 2].min()) < 1e-9


def test_minimum_jerk_strokes_have_bell_shaped_speed():
    stroke = StrokePath(np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0]]), speed_m_s=0.1)
    t = np.linspace(0, stroke.duration_s, 1001)
    v = np.gradient(stroke.displacement(t)[:, 1], t)
    assert abs(np.argmax(v) - 500) <= 1  # peak in the middle
    assert abs(v.max() - 1.875 * 0.1) < 1e-3  # minimum jerk: peak = 15/8 of the mean speed
    assert min_jerk(0.5) == 0.5


def test_path_csv(tmp_path):
    good = tmp_path / "line.csv"
    good.write_text("t_s,x_m,y_m,z_m\n0,0,0,0\n2.0,0,0.1,0\n")
    path = load_path_csv(good)
    np.testing.assert_allclose(path.displacement([1.0, 5.0]), [[0, 0.05, 0], [0, 0.1, 0]])
    script = make_script(ARM, path_csv=good)
    np.testing.assert_allclose(
        script.wrist_position(PATH_START_S + 3.0)[0], script.start_m + [0, 0.1, 0]
    )
    for text, message in [
        ("t,x,y,z\n0,0,0,0\n", "header"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0.1,0\n", "line 3: expected 4 fields"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0.1,0,0\n0.5,0,0,0\n", "must increase"),
        ("t_s,x_m,y_m,z_m\n0,0.1,0,0\n", "must be zero"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,abc,0,0\n", "line 3"),
    ]:
        bad = tmp_path / "bad.csv"
        bad.write_text(text)
        with pytest.raises(CsvFormatError, match=message):
            load_path_csv(bad)
    far = tmp_path / "far.csv"
    far.write_text("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0.3,0,0\n")
    with pytest.raises(ValueError, match="reach"):
        make_script(ARM, path_csv=far)
