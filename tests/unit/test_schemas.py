"""Message models: validation of good and bad input, and the committed JSON Schemas."""

import math

import pytest
from pydantic import ValidationError

from schemas import export
from schemas.keys import SessionKeys
from schemas.messages import ALL_MESSAGES, ArmIncrement, EmgFrame, ImuSample, RobotTarget

HEADER = dict(session="s1", seq=0, source_ts_ns=1)


def test_exported_json_schemas_are_current():
    on_disk = {p.name: p.read_text() for p in export.JSON_DIR.glob("*.json")}
    assert on_disk == export.render(), "schemas/json is stale: run `make schemas` and commit"


def test_every_message_has_the_common_header():
    for name, model in ALL_MESSAGES.items():
        fields = model.model_fields
        for field in ("schema_version", "session", "seq", "source_ts_ns", "publish_ts_ns"):
            assert field in fields, f"{name} lacks {field}"


def test_quaternion_is_renormalised_within_tolerance():
    q = (1.005, 0.0, 0.0, 0.0)
    msg = ImuSample(**HEADER, band="upper", quaternion=q)
    assert math.isclose(sum(c * c for c in msg.quaternion), 1.0)


@pytest.mark.parametrize(
    "q", [(0.0, 0.0, 0.0, 0.0), (2.0, 0, 0, 0), (math.nan, 0, 0, 1), (1, 0, 0)]
)
def test_bad_quaternions_are_rejected(q):
    with pytest.raises(ValidationError):
        ImuSample(**HEADER, band="upper", quaternion=q)


def test_emg_frame_shape_and_range():
    EmgFrame(**HEADER, samples=[[0] * 8, [127, -128, 0, 0, 0, 0, 0, 0]])
    for bad in ([[0] * 7], [[0] * 9], [[128] + [0] * 7], []):
        with pytest.raises(ValidationError):
            EmgFrame(**HEADER, samples=bad)


def test_unknown_schema_version_and_fields_are_rejected():
    good = RobotTarget(
        **HEADER, position_m=(0, 0, 0), quaternion=(1, 0, 0, 0), gripper_closed=False, engaged=True
    ).model_dump()
    with pytest.raises(ValidationError):
        RobotTarget.model_validate({**good, "schema_version": 2})
    with pytest.raises(ValidationError):
        RobotTarget.model_validate({**good, "extra": 1})
    with pytest.raises(ValidationError):
        RobotTarget.model_validate({**good, "position_m": (math.inf, 0, 0)})


def test_arm_increment_round_trips_through_json():
    inc = ArmIncrement(
        **HEADER,
        delta_p_m=(0.001, 0, 0),
        delta_q=(1, 0, 0, 0),
        wrist_position_m=(0.4, 0, 0),
        forearm_quaternion=(1, 0, 0, 0),
        prev_seq=-1,
    )
    assert ArmIncrement.model_validate_json(inc.model_dump_json()) == inc


def test_keys_are_namespaced_by_session():
    k = SessionKeys("op1")
    assert k.imu_upper == "teleop/op1/imu/upper"
    assert k.robot_target == "teleop/op1/robot/target"
    assert k.alive("robot") == "teleop/op1/alive/robot"
    with pytest.raises(ValueError):
        SessionKeys("bad/session")
