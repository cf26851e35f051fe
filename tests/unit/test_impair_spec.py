"""Parsing the --impair / TELEOP_IMPAIR spec: values, defaults, clear errors, round trip."""

import pytest

from common.impair import DEFAULT_KEYS, ENV_VAR, Impairment


def test_any_subset_parses():
    spec = Impairment.parse("loss=0.05,delay=20")
    assert (spec.loss, spec.delay_ms, spec.burst_ms, spec.dup) == (0.05, 20.0, 0.0, 0.0)
    full = Impairment.parse(
        " loss=0.1 , burst=40,delay=5,jitter=3,dup=0.01,reorder=0.02,seed=7,keys=a/b|c/** "
    )
    assert full == Impairment(
        loss=0.1,
        burst_ms=40,
        delay_ms=5,
        jitter_ms=3,
        dup=0.01,
        reorder=0.02,
        seed=7,
        keys=("a/b", "c/**"),
    )


@pytest.mark.parametrize(
    "spec",
    [
        "loss=0.05,delay=20",
        "loss=0.1,burst=40,jitter=3.5,seed=-2,keys=x/*",
        "dup=1,reorder=0.123456789",
    ],
)
def test_str_round_trips(spec):
    parsed = Impairment.parse(spec)
    assert Impairment.parse(str(parsed)) == parsed
    assert Impairment.from_env(parsed.to_env()) == parsed


@pytest.mark.parametrize(
    "text,message",
    [
        ("lose=0.1", "unknown impairment 'lose'"),
        ("loss=1.5", r"loss must be a probability in \[0, 1\], got 1.5"),
        ("dup=-0.1", "dup must be a probability"),
        ("loss=abc", "loss must be a probability, got 'abc'"),
        ("delay=fast", "delay must be a number of milliseconds, got 'fast'"),
        ("delay=-5", "delay must be a duration in ms, >= 0"),
        ("jitter=nan", "jitter must be a number"),
        ("delay=inf", "delay must be a duration"),
        ("loss", "expected NAME=VALUE"),
        ("loss=", "expected NAME=VALUE"),
        ("loss=0.1,,delay=3", "empty item"),
        ("loss=0.1,loss=0.2", "given twice"),
        ("burst=20", "burst needs loss > 0"),
        ("seed=1.5", "seed must be an integer"),
        ("keys=", "expected NAME=VALUE"),
        ("keys=|", "at least one key expression"),
        ("keys=a//b", "not a key expression"),
    ],
)
def test_bad_specs_say_what_is_wrong(text, message):
    with pytest.raises(ValueError, match=message):
        Impairment.parse(text)


def test_environment_variable_unset_or_empty_means_no_impairment():
    assert Impairment.from_env({}) is None
    assert Impairment.from_env({ENV_VAR: "  "}) is None
    assert Impairment.from_env({ENV_VAR: "loss=0.2"}) == Impairment(loss=0.2)


def test_default_key_filter_is_sensor_data_and_increments():
    spec = Impairment(loss=0.1)
    assert spec.keys == DEFAULT_KEYS
    for key in (
        "teleop/demo/imu/upper",
        "teleop/demo/imu/forearm",
        "teleop/x/emg/raw",
        "teleop/x/arm/increment",
    ):
        assert spec.applies_to(key), key
    for key in (
        "teleop/demo/robot/target",
        "teleop/demo/stats/ingest",
        "teleop/demo/cmd",
        "teleop/demo/emg/model",
        "teleop/demo/grip",
    ):
        assert not spec.applies_to(key), key
    assert Impairment(keys=("teleop/*/grip",)).applies_to("teleop/demo/grip")
