"""Fuzzing Bus.decode for every message model: it returns None (and counts a drop) or a valid model.

Inputs: random bytes, truncated and byte-flipped valid payloads, oversized payloads, and valid
JSON with NaN/inf/huge numbers, wrong shapes and types, non-unit quaternions, unknown fields and
unknown schema versions. A "valid model" re-validates from its own JSON, has only finite floats
and unit quaternions.
"""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.bus import MAX_PAYLOAD_BYTES, Bus
from schemas.messages import (
    ALL_MESSAGES,
    QUATERNION_NORM_TOLERANCE,
    ArmIncrement,
    Command,
    EmgFrame,
    EmgModel,
    GripState,
    ImuSample,
    LoopStats,
    Message,
    OperatorTruth,
    RobotState,
    RobotStatus,
    RobotTarget,
    ServiceStats,
    TaskOutcome,
    TaskState,
)

FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
KEY = "teleop/fuzz/any"
Q = (0.7071067811865476, 0.0, 0.7071067811865476, 0.0)
HEAD = dict(
    session="fuzz",
    seq=3,
    source_ts_ns=1_700_000_000_000_000_000,
    publish_ts_ns=1_700_000_000_000_000_001,
)

#: One valid instance of every model, with every optional field set (so mutations reach them).
EXAMPLES: dict[str, Message] = {
    type(m).__name__: m
    for m in (
        ImuSample(
            **HEAD, band="forearm", quaternion=Q, gyro_dps=(1.0, -2.0, 3.0), accel_g=(0.0, 0.0, 1.0)
        ),
        EmgFrame(**HEAD, samples=[[-128, -1, 0, 1, 2, 3, 4, 127]] * 2, sample_rate_hz=200.0),
        GripState(**HEAD, probability=0.8, closed=True),
        ArmIncrement(
            **HEAD,
            delta_p_m=(0.001, 0.0, -0.002),
            delta_q=(1.0, 0.0, 0.0, 0.0),
            wrist_position_m=(0.3, 0.1, -0.2),
            forearm_quaternion=Q,
            prev_seq=2,
        ),
        RobotTarget(
            **HEAD, position_m=(0.4, 0.0, 0.5), quaternion=Q, gripper_closed=False, engaged=True
        ),
        RobotState(
            **HEAD,
            measured_ts_ns=5,
            joint_positions_rad=[0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8],
            ee_position_m=(0.4, 0, 0.5),
            ee_quaternion=Q,
            gripper_width_m=0.04,
            status=RobotStatus.SPEED_LIMITED,
            engaged=True,
        ),
        Command(**HEAD, kind="estop", issuer="operator"),
        OperatorTruth(
            **HEAD, wrist_position_m=(0.3, 0.1, -0.2), forearm_quaternion=Q, grip_intent=False
        ),
        EmgModel(**HEAD, skops_b64="UEsDBBQAAAAIAA=="),
        TaskState(
            **HEAD,
            task="pick_and_place",
            scene_seed=4,
            outcome=TaskOutcome.SUCCESS,
            steps_done=2,
            steps_total=2,
            elapsed_s=10.2,
            completion_time_s=10.1,
            detail="placed",
            object_position_m=(0.3, -0.2, 0.365),
            object_quaternion=Q,
        ),
        ServiceStats(
            **HEAD,
            service="sync",
            counters={"received:x": 3},
            loops={
                "main": LoopStats(
                    rate_hz=1000.0, period_p50_us=1000.0, jitter_p99_us=20.0, overruns=0, ticks=1000
                )
            },
            timings_us={"ik": {"p50": 18.0, "p99": 40.0}},
        ),
    )
}
MODELS = sorted(ALL_MESSAGES)
models = st.sampled_from(MODELS)


def test_every_model_has_a_valid_example():
    assert set(EXAMPLES) == set(ALL_MESSAGES)
    for name, msg in EXAMPLES.items():
        assert _decode(name, msg.model_dump_json().encode()) == msg


def _floats(value):
    if isinstance(value, float):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _floats(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _floats(v)


def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    return a == b


def _assert_valid(model: type[Message], msg: Message) -> None:
    assert type(msg) is model
    # Its own JSON validates again (equal up to the last bit of a renormalised quaternion).
    again = model.model_validate_json(msg.model_dump_json())
    assert _close(again.model_dump(), msg.model_dump())
    assert all(math.isfinite(x) for x in _floats(msg.model_dump()))
    for name in model.model_fields:
        if "quaternion" in name or name == "delta_q":
            q = getattr(msg, name)
            assert abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 1e-9, name


def _decode(name: str, payload: bytes) -> Message | None:
    """Decode on a fresh bus; check the counting contract, then the result."""
    model = ALL_MESSAGES[name]
    bus = Bus(None, "fuzz")  # decode needs no session
    msg = bus.decode(KEY, payload, model)  # must never raise
    assert bus.received[KEY] == 1
    assert bus.dropped[KEY] == (0 if msg is not None else 1)
    if msg is not None:
        _assert_valid(model, msg)
    return msg


def _json(name: str) -> dict:
    return json.loads(EXAMPLES[name].model_dump_json())


def _paths(value, path=()):
    """Every location in a JSON document (dict keys and list indices), leaves and inner nodes."""
    yield path
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, path + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, path + (i,))


def _replace(doc, path, new):
    if not path:
        return new
    target = doc
    for p in path[:-1]:
        target = target[p]
    target[path[-1]] = new
    return doc


NASTY = st.one_of(
    st.sampled_from(
        [
            math.nan,
            math.inf,
            -math.inf,
            1e308,
            -1e308,
            5e-324,
            0.0,
            -0.0,
            10**400,
            -(10**400),
            2**63,
            -1,
            None,
            True,
            False,
            "",
            "NaN",
            "1e999",
            [],
            {},
            [[[]]],
            "x" * 10_000,
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.text(max_size=50),
    st.lists(st.floats(), max_size=20),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


@FUZZ
@given(name=models, payload=st.binary(max_size=4096))
def test_random_bytes(name, payload):
    _decode(name, payload)


@FUZZ
@given(name=models, data=st.data())
def test_truncated_payloads_are_dropped(name, data):
    payload = EXAMPLES[name].model_dump_json().encode()
    cut = data.draw(st.integers(0, len(payload) - 1))
    assert _decode(name, payload[:cut]) is None


@FUZZ
@given(name=models, data=st.data())
def test_byte_flips(name, data):
    payload = bytearray(EXAMPLES[name].model_dump_json().encode())
    for _ in range(data.draw(st.integers(1, 5))):
        payload[data.draw(st.integers(0, len(payload) - 1))] = data.draw(st.integers(0, 255))
    _decode(name, bytes(payload))


@FUZZ
@given(name=models, data=st.data(), new=NASTY)
def test_any_field_replaced_by_anything(name, data, new):
    doc = _json(name)
    path = data.draw(st.sampled_from(list(_paths(doc))))
    doc = _replace(doc, path, new)
    _decode(name, json.dumps(doc, allow_nan=True).encode())


def _get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


FLOAT_PATHS = {
    name: [p for p in _paths(_json(name)) if p and isinstance(_get(_json(name), p), float)]
    for name in MODELS
}


@FUZZ
@given(
    name=st.sampled_from([n for n in MODELS if FLOAT_PATHS[n]]),
    data=st.data(),
    literal=st.sampled_from(["NaN", "Infinity", "-Infinity", "1e400", "-1e999"]),
)
def test_non_finite_floats_are_rejected(name, data, literal):
    path = data.draw(st.sampled_from(FLOAT_PATHS[name]))
    text = json.dumps(_replace(_json(name), path, "__BAD__")).replace('"__BAD__"', literal)
    assert _decode(name, text.encode()) is None


QUATERNION_FIELDS = {
    name: [f for f in ALL_MESSAGES[name].model_fields if "quaternion" in f or f == "delta_q"]
    for name in MODELS
}
WITH_QUATERNIONS = [n for n in MODELS if QUATERNION_FIELDS[n]]


@FUZZ
@given(
    name=st.sampled_from(WITH_QUATERNIONS),
    data=st.data(),
    scale=st.one_of(st.floats(0.0, 3.0), st.floats(0.97, 1.03)),
)
def test_non_unit_quaternions_are_rejected_or_renormalised(name, data, scale):
    field = data.draw(st.sampled_from(QUATERNION_FIELDS[name]))
    doc = _json(name)
    doc[field] = [c * scale for c in doc[field]]
    msg = _decode(name, json.dumps(doc).encode())
    norm_error = abs(scale - 1.0)
    if norm_error > QUATERNION_NORM_TOLERANCE * 1.0001:
        assert msg is None
    elif norm_error < QUATERNION_NORM_TOLERANCE * 0.9999:
        assert msg is not None  # renormalised (checked in _assert_valid)


@FUZZ
@given(
    name=models,
    version=st.one_of(
        st.integers().filter(lambda v: v != 1), st.sampled_from(["1", 1.5, None, "v1"])
    ),
)
def test_unknown_schema_versions_are_rejected(name, version):
    doc = _json(name)
    doc["schema_version"] = version
    assert _decode(name, json.dumps(doc).encode()) is None


@FUZZ
@given(name=models, field=st.text(min_size=1, max_size=20), value=NASTY)
def test_unknown_or_missing_fields_are_rejected(name, field, value):
    doc = _json(name)
    if field in doc:
        return
    extra = dict(doc, **{field: value})
    assert _decode(name, json.dumps(extra, allow_nan=True).encode()) is None
    required = [k for k, f in ALL_MESSAGES[name].model_fields.items() if f.is_required()]
    missing = dict(doc)
    del missing[required[len(field) % len(required)]]
    assert _decode(name, json.dumps(missing).encode()) is None


@FUZZ
@given(name=models, other=models)
def test_another_models_payload(name, other):
    msg = _decode(name, EXAMPLES[other].model_dump_json().encode())
    assert (msg is None) == (name != other)


@FUZZ
@given(name=models, depth=st.integers(1, 20_000), shape=st.sampled_from(["[", '{"a":', '[{"x":[']))
def test_deep_nesting(name, depth, shape):
    _decode(name, (shape * depth).encode())


@pytest.mark.parametrize("name", ["EmgModel", "EmgFrame"])
def test_oversized_payloads_are_dropped_before_parsing(name):
    doc = _json(name)
    if name == "EmgModel":
        doc["skops_b64"] = "A" * MAX_PAYLOAD_BYTES  # a valid-looking model above the byte limit
    else:
        doc["samples"] = doc["samples"] * (MAX_PAYLOAD_BYTES // 30)
    payload = json.dumps(doc).encode()
    assert len(payload) > MAX_PAYLOAD_BYTES
    assert _decode(name, payload) is None
    assert _decode(name, b" " * (MAX_PAYLOAD_BYTES + 1)) is None
