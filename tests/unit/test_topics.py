"""The topic registry (schemas/topics.py) and what is derived from it: key helpers, the model
lookup, the README's table, the viewer's subscriptions."""

from __future__ import annotations

import pytest

from deploy.zenoh import policy
from schemas import messages as m
from schemas import topics
from schemas.keys import SessionKeys, model_of
from schemas.topics import TOPICS

S = SessionKeys("s")


def test_the_readme_key_table_is_the_registry():
    text = topics.README.read_text()
    assert topics.TABLE_START in text, "README.md lost its generated key table"
    assert topics.with_table(text) == text, (
        "README.md's key table is stale: run python -m schemas.topics"
    )


def test_the_readme_table_names_what_the_registry_knows():
    table = topics.markdown_table()
    assert "| `task` | `TaskState` | robot |" in table
    assert "| `grip` | `GripState` | emg, ingest |" in table
    assert "| `arm/increment` | `ArmIncrement` | kinematics, ingest |" in table


def test_every_topic_has_a_publisher_and_a_subscriber_among_known_names():
    known = set(policy.USERS) | set(policy.LOCAL_ONLY)
    assert len(TOPICS) == len(topics.BY_KEY) >= 13  # one entry per key
    for t in TOPICS:
        assert t.subscribers and (t.publishers or t.per_publisher), t.key
        assert set(t.publishers) | set(t.subscribers) <= known, t.key


def test_the_key_helpers_spell_the_registry():
    assert (
        S.emg_raw == "teleop/s/emg/raw"
        and S.command == "teleop/s/cmd"
        and S.task == "teleop/s/task"
    )
    assert S.imu("upper") == S.imu_upper == "teleop/s/imu/upper"
    assert S.stats("robot") == "teleop/s/stats/robot" and S.stats_all == "teleop/s/stats/*"
    assert S.alive("sync") == "teleop/s/alive/sync" and S.alive_all == "teleop/s/alive/*"
    with pytest.raises(KeyError, match="no topic 'imu/elbow'"):
        S.imu("elbow")


def test_the_model_lookup_is_the_registry():
    for t in TOPICS:
        assert model_of(S.key(t.key, "robot")) is t.model, t.key
    assert model_of("teleop/s/imu/elbow") is None
    assert model_of("teleop/s/stats/viewer") is m.ServiceStats
