"""The access-control table (deploy/zenoh/policy.py) and the files generated from it."""

from __future__ import annotations

import inspect
import re
import stat
from pathlib import Path

import pytest
import zenoh

from deploy.zenoh import make_credentials, policy
from schemas.keys import SessionKeys
from schemas.topics import TOPICS

REPO = Path(__file__).resolve().parents[2]
S = SessionKeys("s")
USERS = set(policy.USERS)


def _concrete_keys() -> list[str]:
    """Every key a publisher can use, from the topic registry itself (not a copy of the list)."""
    return [S.key(t.key, "sync") for t in TOPICS]


def test_every_key_of_the_schema_has_a_publisher_and_a_reader():
    keys = _concrete_keys()
    assert len(keys) >= 12
    for key in keys:
        assert any(policy.may_publish(u, key) for u in USERS), key
        assert any(
            policy.may_subscribe(u, key) for u in USERS - set(policy.WHOLE_SESSION_READERS)
        ), key


def _who(check, key):
    return {u for u in USERS if check(u, key)}


def test_the_safety_relevant_grants():
    assert _who(policy.may_publish, S.robot_target) == {"sync"}
    assert (
        _who(policy.may_publish, S.imu_upper)
        == _who(policy.may_publish, S.imu_forearm)
        == {"ingest"}
    )
    assert _who(policy.may_publish, S.emg_raw) == {"ingest"}
    assert _who(policy.may_subscribe, S.emg_raw) == {"emg", "viewer", "recorder", "calibrator"}
    assert _who(policy.may_publish, S.emg_model) == {"calibrator"}
    for user in USERS:
        assert policy.may_publish(user, S.stats(user)) and policy.may_publish(user, S.alive(user))
        others = USERS - {user}
        assert not any(policy.may_publish(other, S.stats(user)) for other in others)
        assert not any(policy.may_publish(other, S.alive(user)) for other in others)
    # sync watches the robot's token (it opens the clutch when the robot dies), no other service's
    assert policy.may_subscribe("sync", S.alive("robot"))
    assert not any(policy.may_subscribe("sync", S.alive(u)) for u in USERS - {"robot"})


def test_access_control_block_is_consistent():
    acl = policy.access_control()
    rule_ids = [r["id"] for r in acl["rules"]]
    assert len(rule_ids) == len(set(rule_ids))
    subject_ids = {s["id"] for s in acl["subjects"]}
    assert subject_ids == USERS
    for p in acl["policies"]:
        assert set(p["rules"]) <= set(rule_ids) and set(p["subjects"]) <= subject_ids, p["id"]
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    # Directional rules only: the right to publish a key never carries the right to read it.
    assert all(len(r["flows"]) == 1 for r in acl["rules"])


def test_committed_files_are_the_generated_ones():
    assert policy.main(["--check"]) == 0, "run: python -m deploy.zenoh.policy"


@pytest.mark.parametrize(
    "path", sorted((REPO / "deploy" / "zenoh").rglob("*.json5")), ids=lambda p: p.name
)
def test_every_configuration_is_valid_for_zenoh(path):
    zenoh.Config.from_file(str(path))  # raises on any unknown field or message name


def test_make_credentials_writes_private_matching_files(tmp_path):
    out = tmp_path / "zenoh"
    passwords = make_credentials.make(out)
    assert set(passwords) == USERS and len(set(passwords.values())) == len(USERS)
    assert make_credentials.read_dictionary(out / "credentials.txt") == passwords
    for user, password in passwords.items():
        path = out / f"{user}.json5"
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        conf = zenoh.Config.from_file(str(path))
        assert conf.get_json("transport/auth/usrpwd/user") == f'"{user}"'
        assert conf.get_json("transport/auth/usrpwd/password") == f'"{password}"'
    # A re-run keeps the passwords (hosts stay connected), --force rotates them.
    assert make_credentials.make(out) == passwords
    assert set(make_credentials.make(out, force=True).values()).isdisjoint(passwords.values())


def test_the_example_credentials_are_not_the_committed_passwords():
    example = make_credentials.read_dictionary(
        REPO / "deploy" / "zenoh" / "credentials.example.txt"
    )
    assert set(example) == USERS
    assert all(p.startswith("example-only-") for p in example.values())


# -- the services' own code against the table ----------------------------------------------------
_USE = re.compile(
    r"\.(subscribe|publisher|declare_subscriber)\(\s*(?:\w+\.)*keys\.(\w+)(?:\(\s*(['\"]?)(\w*)\3\s*\))?"
)


def _key_uses(path: Path) -> list[tuple[str, str]]:
    """(subscribe|publisher, concrete key) for each `.subscribe(...keys.X` in a source file (a
    liveliness ``declare_subscriber`` is a subscription too)."""
    uses = []
    for verb, attr, _, arg in _USE.findall(path.read_text()):
        verb = "subscribe" if verb == "declare_subscriber" else verb
        member = getattr(SessionKeys, attr, None)
        if isinstance(member, property):
            uses.append((verb, getattr(S, attr)))
        elif inspect.isfunction(member):
            uses.append((verb, getattr(S, attr)(arg or "x")))
    return uses


#: Tools outside the service processes, by the user they run as.
TOOLS = {"teleop/emg/cli.py": "calibrator", "teleop/tracking.py": "operator"}


def _sources():
    for name in policy.SERVICES:
        for path in sorted((REPO / "services" / name).glob("*.py")):
            yield path, TOOLS.get(str(path.relative_to(REPO)), name)
    for rel, user in TOOLS.items():
        if not rel.startswith("services/"):
            yield REPO / rel, user


def test_each_process_uses_only_keys_its_user_is_granted():
    checked = 0
    for path, user in _sources():
        for verb, key in _key_uses(path):
            allowed = (
                policy.may_subscribe(user, key)
                if verb == "subscribe"
                else policy.may_publish(user, key)
            )
            assert allowed, (
                f"{path.relative_to(REPO)}: {user} may not {verb} {key} (deploy/zenoh/policy.py)"
            )
            checked += 1
    assert (
        checked >= 6
    )  # the scan does find uses (the viewer's come from the registry, as the ACL does)
