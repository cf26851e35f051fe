"""Who may publish and who may subscribe what: the one table behind every file in deploy/zenoh/.

The zenoh router enforces it (``access_control`` with ``default_permission: "deny"``): each
process authenticates with its own user name (``transport/auth/usrpwd``), and a message that no
rule allows for that user is dropped at the router. The flows are the topic registry's
(``schemas/topics.py``: who publishes and who subscribes each key, for any session), so a renamed
key or a new reader changes the policy with it.

Regenerate the committed configurations after changing the table (a test checks they match)::

    python -m deploy.zenoh.policy    # router.json5, <user>.json5, tls/*.json5, the README's table

Real passwords never enter the repository: ``python -m deploy.zenoh.make_credentials`` writes
the router's dictionary and the filled-in client configurations under ``out/zenoh/``.

How a zenoh 1.10 router applies a rule (observed, see tests/integration/test_acl_router.py):
messages from a client are *ingress*, messages to it *egress*; a message's key expression must be
*included* in a rule's. A publisher needs ``put`` ingress and ``declare_subscriber`` egress: without
the latter it never learns that a subscriber exists and its session does not even send the data.
Because subscribers use wildcards (``stats/*``, ``teleop record``'s ``teleop/<s>/**``), every user
may learn of every subscription (metadata only, it lets no data through). A subscriber needs
``declare_subscriber`` ingress and ``put`` egress. A liveliness token needs ``liveliness_token``
ingress; a watcher needs ``declare_liveliness_subscriber``/``liveliness_query`` ingress and
``liveliness_token``/``reply`` egress. The rules below are therefore directional, never both flows
at once, so that the right to publish a key never implies the right to read it.
"""

from __future__ import annotations

import copy
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from common.generated_files import write_or_check
from schemas.keys import SessionKeys
from schemas.topics import OWN_NAME, TOPICS, Topic, topic

HERE = Path(__file__).resolve().parent

#: Every user name of the deployment, with where it runs: one per service process, plus the
#: operator's console, the EMG calibration tool and ``teleop record``.
USERS: dict[str, str] = {
    "ingest": "operator host: armband drivers / virtual operator",
    "emg": "operator host: grasp recognition",
    "kinematics": "operator host: arm pose increments",
    "sync": "robot host: target synchronisation and smoothing",
    "robot": "robot host: IK and the arm",
    "viewer": "any host: rerun viewer",
    "recorder": "any host: teleop record (mcap)",
    "operator": "operator console: teleop up, commands",
    "calibrator": (
        "operator host: teleop emg calibrate (records the operator's EMG, uploads a model)"
    ),
}

#: Services the launcher and docker-compose run (each gets a client configuration).
SERVICES = ("ingest", "emg", "kinematics", "sync", "robot", "viewer")

#: Reads every key of a session (``teleop record`` subscribes to ``teleop/<s>/**``).
WHOLE_SESSION_READERS = ("recorder",)

# The keys of schemas/keys.py for any session: built with a placeholder session, then widened.
_PLACEHOLDER = "SESSIONPLACEHOLDER"
_K = SessionKeys(_PLACEHOLDER)
#: Placeholder for the user name in per-user keys (stats/<service>, alive/<service>).
_USER = "{user}"


def _any_session(key: str) -> str:
    return key.replace(_PLACEHOLDER, "*")


@dataclass(frozen=True)
class Flow:
    """One key expression (any session): who may publish on it, who may subscribe to it.

    ``per_user`` keys end in the publisher's own user name: each publisher may publish only on
    its own key, readers subscribe to all of them with ``*`` in that place.
    """

    key: str
    message: str
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    per_user: bool = False

    def publish_key(self, user: str) -> str:
        return self.key.replace(_USER, user)

    @property
    def subscribe_key(self) -> str:
        return self.key.replace(_USER, "*")


_EVERY_USER = tuple(USERS)

#: Names in the topic registry that are not users here: the latency bench's probe runs beside a
#: local stack only (no router of this deployment).
LOCAL_ONLY = ("bench",)


def _flow(t: Topic) -> Flow:
    """A registry topic as a flow between this deployment's users."""

    def users(names):
        return tuple(n for n in names if n not in LOCAL_ONLY)

    return Flow(
        _K.key(t.key, _USER) if t.per_publisher else _K.key(t.key),
        t.model.__name__ if t.model else "liveliness",
        users(t.publishers) or _EVERY_USER,
        users(t.subscribers),
        per_user=t.per_publisher,
    )


#: The matrix (publish → subscribe): the topic registry's (schemas/topics.py), liveliness apart.
FLOWS: tuple[Flow, ...] = tuple(_flow(t) for t in TOPICS if t.model is not None)
#: Liveliness tokens: every user declares its own, monitors watch them all.
ALIVE = _flow(topic(f"alive/{OWN_NAME}"))
#: Services that watch one other service's token: sync opens the clutch the moment the robot's
#: token goes (services/sync/node.py), before a restarted robot could follow the old engagement.
WATCHED: tuple[Flow, ...] = (Flow(_K.alive("robot"), "liveliness", ("robot",), ("sync",)),)

_PUBLISH = ((("put", "delete"), "ingress"),)
_DISCOVER = ((("declare_subscriber",), "egress"),)
_SUBSCRIBE = (("declare_subscriber",), "ingress"), (("put", "delete"), "egress")
_TOKEN = ((("liveliness_token",), "ingress"),)
_WATCH = (
    (("declare_liveliness_subscriber", "liveliness_query"), "ingress"),
    (("liveliness_token", "reply"), "egress"),
)


def access_control() -> dict:
    """The router's ``access_control`` block: default deny, one directional rule set per grant."""
    rules: list[dict] = []
    policies: list[dict] = []

    def grant(name: str, key: str, parts, users) -> None:
        ids = []
        for messages, flow in parts:
            rule_id = f"{name} {flow} {_any_session(key)}"
            rules.append(
                {
                    "id": rule_id,
                    "messages": list(messages),
                    "flows": [flow],
                    "permission": "allow",
                    "key_exprs": [_any_session(key)],
                }
            )
            ids.append(rule_id)
        policies.append(
            {"id": f"{name} {_any_session(key)}", "rules": ids, "subjects": sorted(users)}
        )

    for flow in FLOWS:
        if flow.per_user:
            for user in flow.publishers:
                grant("publish", flow.publish_key(user), _PUBLISH, [user])
        else:
            grant("publish", flow.key, _PUBLISH, flow.publishers)
        grant("subscribe", flow.subscribe_key, _SUBSCRIBE, flow.subscribers)
    grant("subscribe", _K.all, _SUBSCRIBE, WHOLE_SESSION_READERS)
    grant("discover", _K.all, _DISCOVER, USERS)
    for user in ALIVE.publishers:
        grant("token", ALIVE.publish_key(user), _TOKEN, [user])
    grant("watch", ALIVE.subscribe_key, _WATCH, ALIVE.subscribers)
    for flow in WATCHED:
        grant("watch", flow.key, _WATCH, flow.subscribers)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [{"id": user, "usernames": [user]} for user in USERS],
        "policies": policies,
    }


def may_publish(user: str, key: str) -> bool:
    """Whether the table lets ``user`` publish on the concrete ``key`` (used by tests)."""
    return any(
        user in f.publishers and _matches(f.publish_key(user), key) for f in FLOWS + (ALIVE,)
    )


def may_subscribe(user: str, key: str) -> bool:
    """Whether the table lets ``user`` subscribe to the concrete ``key`` (used by tests)."""
    if user in WHOLE_SESSION_READERS:
        return True
    return any(
        user in f.subscribers and _matches(f.subscribe_key, key) for f in FLOWS + (ALIVE,) + WATCHED
    )


def _matches(pattern: str, key: str) -> bool:
    """Single-chunk ``*`` matching of a concrete key (our patterns use no ``**`` but the root)."""
    p, k = _any_session(pattern).split("/"), key.split("/")
    return len(p) == len(k) and all(a == "*" or a == b for a, b in zip(p, k))


# -- configuration files ------------------------------------------------------------------------
DOCKER_ROUTER = "router"
PORT = 7447
#: Where the router finds its user:password dictionary (mounted there by deploy/compose.secure.yml).
DICTIONARY_FILE = "/deploy/zenoh/secrets/credentials.txt"
PASSWORD_PLACEHOLDER = "SET-BY-make_credentials"
#: TLS material inside a container / on a host (make_test_certs.sh writes these names).
TLS_DIR = "/deploy/zenoh/tls/certs"


#: A subscriber that falls behind (the viewer, on a busy host) must not hold up the others: by
#: default the router waits up to 1 ms for room in its queue before dropping each droppable
#: message, and with the 1 kHz targets queued behind those waits the robot's arrived over 100 ms
#: late (STALE_TARGET). 100 µs: at 0 it dropped bursts of three to a subscriber that kept up.
ROUTER_TRANSPORT = {
    "link": {"tx": {"queue": {"congestion_control": {"drop": {"wait_before_drop": 100}}}}}
}


def router_config(
    listen: list[str] | None = None,
    dictionary_file: str = DICTIONARY_FILE,
    tls_dir: str | None = None,
) -> dict:
    """The router: authenticate every client by user/password, then apply the table."""
    proto = "tls" if tls_dir else "tcp"
    conf: dict = {
        "mode": "router",
        "listen": {"endpoints": listen or [f"{proto}/[::]:{PORT}"]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "auth": {"usrpwd": {"dictionary_file": dictionary_file}},
            **copy.deepcopy(ROUTER_TRANSPORT),
        },
        "access_control": access_control(),
    }
    if tls_dir:
        conf["transport"]["link"]["tls"] = {
            "root_ca_certificate": f"{tls_dir}/ca.pem",
            "listen_certificate": f"{tls_dir}/router.pem",
            "listen_private_key": f"{tls_dir}/router-key.pem",
        }
    return conf


def client_config(
    user: str,
    password: str = PASSWORD_PLACEHOLDER,
    connect: list[str] | None = None,
    tls_dir: str | None = None,
) -> dict:
    """One service's session: a client of the router, authenticated as ``user``."""
    if user not in USERS:
        raise ValueError(f"unknown user {user!r}; the policy knows {', '.join(USERS)}")
    proto = "tls" if tls_dir else "tcp"
    conf: dict = {
        "mode": "client",
        "connect": {"endpoints": connect or [f"{proto}/{DOCKER_ROUTER}:{PORT}"]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": user, "password": password}}},
    }
    if tls_dir:
        # The client checks the router's certificate against our CA (name: the router's host).
        conf["transport"]["link"] = {"tls": {"root_ca_certificate": f"{tls_dir}/ca.pem"}}
    return conf


def _dump(value, indent: str = "") -> str:
    """JSON with one key per line but lists of strings on one line (readable rules)."""
    inner = indent + "  "
    if isinstance(value, dict):
        items = [f"{inner}{json.dumps(k)}: {_dump(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[\n" + ",\n".join(inner + _dump(v, inner) for v in value) + f"\n{indent}]"
    return json.dumps(value)


def render(conf: dict, what: str, tool: str = "deploy.zenoh.policy") -> str:
    """JSON (valid JSON5) with a header saying where it comes from."""
    header = (
        f"// {what}\n// Generated by `python -m {tool}` from the table in deploy/zenoh/policy.py: "
        "edit the table, not this file.\n"
    )
    return header + _dump(conf) + "\n"


#: Where each container finds its configuration (teleop/compose_gen.py mounts it there).
CONTAINER_DIR = "/deploy/zenoh"


_TABLE_START, _TABLE_END = "<!-- policy table (generated) -->\n", "<!-- end of policy table -->\n"


def markdown_table() -> str:
    """The matrix as README.md shows it (whole-session readers included in every data row)."""
    rows = ["| key (any session) | message | publish | subscribe |", "|---|---|---|---|"]
    for flow in FLOWS + (ALIVE,) + WATCHED:
        key = flow.key.replace(_K.prefix + "/", "").replace(_USER, "<user>")
        publishers = "that user only" if flow.per_user else ", ".join(sorted(flow.publishers))
        liveliness = flow.message == "liveliness"
        readers = set(flow.subscribers) | (
            set(ALIVE.subscribers) if liveliness else set(WHOLE_SESSION_READERS)
        )
        rows.append(f"| `{key}` | {flow.message} | {publishers} | {', '.join(sorted(readers))} |")
    return "\n".join(rows) + "\n"


def _readme(text: str) -> str:
    head, _, rest = text.partition(_TABLE_START)
    _, _, tail = rest.partition(_TABLE_END)
    return head + _TABLE_START + markdown_table() + _TABLE_END + tail


def generated_files() -> dict[Path, str]:
    """Every committed configuration, by path relative to deploy/zenoh/."""
    files: dict[Path, str] = {Path("README.md"): _readme((HERE / "README.md").read_text())}
    for tls_dir, sub in ((None, Path()), (TLS_DIR, Path("tls"))):
        variant = " over TLS" if tls_dir else ""
        files[sub / "router.json5"] = render(
            router_config(tls_dir=tls_dir),
            f"zenoh router{variant}: user/password authentication, default-deny access control.",
        )
        for user in USERS:
            files[sub / f"{user}.json5"] = render(
                client_config(user, tls_dir=tls_dir),
                f"zenoh client{variant} for user {user!r} ({USERS[user]}). The password is a "
                "placeholder: make_credentials writes the real file.",
            )
    return files


def main(argv: list[str] | None = None) -> int:
    return write_or_check(
        generated_files(), HERE, "python -m deploy.zenoh.policy", __doc__.split("\n")[0], argv
    )


if __name__ == "__main__":
    sys.exit(main())
