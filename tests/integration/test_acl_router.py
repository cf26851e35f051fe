"""Access control over a real router: ``python -m teleop.router -c`` with the generated ACL.

Negative checks are made deterministic by ordering instead of waiting: the denied message and
an allowed *marker* leave the same sender on the same link and reach the witness on the same link,
so once the marker has arrived, a forwarded denied message would have arrived before it.
"""

from __future__ import annotations

import json
import secrets
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from common.bus import Bus
from common.net import free_tcp_port, wait_for_tcp
from common.service import ServiceContext
from deploy.zenoh import policy
from schemas.keys import SessionKeys
from schemas.messages import (
    ArmIncrement,
    Command,
    CommandKind,
    EmgFrame,
    GripState,
    RobotTarget,
    ServiceStats,
)
from services.sync.node import SyncNode
from services.sync.smoother import make_smoother
from services.sync.synchroniser import Synchroniser

KEYS = SessionKeys("acl")
#: Authenticated (it is in the router's dictionary) but in no policy.
GUEST = "guest"


def _wait(pred, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.02)
    return pred()


class SecureRouter:
    """A router subprocess with the generated ACL and throw-away credentials."""

    def __init__(self, tmp: Path, endpoint: str, conf: dict, passwords: dict[str, str]):
        self.endpoint, self.passwords = endpoint, passwords
        path = tmp / "router.json5"
        path.write_text(policy.render(conf, "test router"))
        self.log = tmp / "router.log"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "teleop.router", "-c", str(path)],
            stdout=self.log.open("w"),
            stderr=subprocess.STDOUT,
        )

    def config(self, user: str, password: str | None = None, **kw) -> zenoh.Config:
        conf = policy.client_config(
            user if user in policy.USERS else "operator",
            password or self.passwords.get(user, "x"),
            connect=[self.endpoint],
            **kw,
        )
        conf["transport"]["auth"]["usrpwd"]["user"] = user
        return zenoh.Config.from_json5(json.dumps(conf))

    def open(self, user: str, password: str | None = None, **kw) -> zenoh.Session:
        return zenoh.open(self.config(user, password, **kw))

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _start(tmp: Path, proto: str = "tcp", tls_dir: str | None = None) -> SecureRouter:
    passwords = {user: secrets.token_urlsafe(12) for user in (*policy.USERS, GUEST)}
    creds = tmp / "credentials.txt"
    creds.write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    port = free_tcp_port()
    endpoint = f"{proto}/127.0.0.1:{port}" if proto == "tcp" else f"{proto}/localhost:{port}"
    conf = policy.router_config(listen=[endpoint], dictionary_file=str(creds), tls_dir=tls_dir)
    router = SecureRouter(tmp, endpoint, conf, passwords)
    try:
        wait_for_tcp("127.0.0.1", port, timeout_s=15)
    except TimeoutError as exc:
        router.stop()
        raise AssertionError(f"router did not start: {router.log.read_text()}") from exc
    return router


@pytest.fixture(scope="module")
def router(tmp_path_factory):
    r = _start(tmp_path_factory.mktemp("acl"))
    yield r
    r.stop()


@pytest.fixture
def sessions(router):
    """``open(user)`` -> session, all closed after the test."""
    opened: list[zenoh.Session] = []

    def open_as(user: str) -> zenoh.Session:
        opened.append(router.open(user))
        return opened[-1]

    yield open_as
    for s in opened:
        s.close()


class Inbox:
    """Typed subscriptions of one session, collecting what arrives per key."""

    def __init__(self, session: zenoh.Session, name: str):
        self.bus = Bus(session, name)
        self.got: dict[str, list] = {}
        self._lock = threading.Lock()

    def watch(self, key: str, model) -> Inbox:
        self.bus.subscribe(key, model, self._on)
        return self

    def _on(self, msg, key) -> None:
        with self._lock:
            self.got.setdefault(key, []).append(msg)

    def issuers(self, key: str) -> list[str]:
        """For Command: who sent each; for others, the session field carries the sender's name."""
        with self._lock:
            return [getattr(m, "issuer", m.session) for m in self.got.get(key, [])]


def _target(sender: str, seq: int = 0) -> RobotTarget:
    # The sender's name rides in `session` (a valid id) so the receiver can tell senders apart.
    return RobotTarget(
        session=sender,
        seq=seq,
        source_ts_ns=time.time_ns(),
        position_m=(0.4, 0.0, 0.4),
        quaternion=(1.0, 0.0, 0.0, 0.0),
        gripper_closed=False,
        engaged=True,
    )


def _emg(sender: str, seq: int = 0) -> EmgFrame:
    return EmgFrame(
        session=sender, seq=seq, source_ts_ns=time.time_ns(), samples=[[1] * 8, [-1] * 8]
    )


def _cmd(issuer: str) -> Command:
    return Command(
        session="acl", seq=0, source_ts_ns=time.time_ns(), kind=CommandKind.DISENGAGE, issuer=issuer
    )


def _settle_subscriptions() -> None:
    # Subscriber declarations travel to the router and back to publishers asynchronously.
    time.sleep(0.5)


# -- (a) authentication --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "user,password", [("intruder", "secret"), ("robot", "wrong-password"), ("", "")]
)
def test_unknown_credentials_cannot_open_a_session(router, user, password):
    conf = (
        router.config(user, password)
        if user
        else zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "client",
                    "connect": {"endpoints": [router.endpoint]},
                    "scouting": {"multicast": {"enabled": False}},
                }
            )
        )
    )
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(conf)


def test_known_credentials_open_a_session(router):
    session = router.open("robot")
    try:
        assert str(session.zid())
    finally:
        session.close()


# -- (b) only sync commands the robot -----------------------------------------------------------
def test_only_sync_may_publish_robot_targets(sessions):
    robot = Inbox(sessions("robot"), "robot").watch(KEYS.robot_target, RobotTarget)
    # The recorder reads the whole session: it sees whatever the router lets in.
    witness = (
        Inbox(sessions("recorder"), "recorder")
        .watch(KEYS.robot_target, RobotTarget)
        .watch(KEYS.command, Command)
        .watch(KEYS.stats("viewer"), ServiceStats)
    )
    viewer, ingest, guest = (Bus(sessions(name), name) for name in ("viewer", "ingest", GUEST))
    sync = Bus(sessions("sync"), "sync")
    _settle_subscriptions()

    for name, bus in (("viewer", viewer), ("ingest", ingest), (GUEST, guest)):
        bus.publisher(KEYS.robot_target).put(_target(name))
    # Markers each sender may publish, behind its denied target on the same link.
    ingest.publisher(KEYS.command).put(_cmd("ingest-marker"))
    viewer.publisher(KEYS.stats("viewer")).put(
        ServiceStats(session="viewer", seq=0, source_ts_ns=1, service="viewer")
    )
    assert _wait(
        lambda: (
            witness.issuers(KEYS.command) == ["ingest-marker"]
            and witness.issuers(KEYS.stats("viewer")) == ["viewer"]
        )
    )
    sync.publisher(KEYS.robot_target).put(_target("sync"))

    assert _wait(lambda: robot.issuers(KEYS.robot_target) == ["sync"])
    assert _wait(lambda: witness.issuers(KEYS.robot_target) == ["sync"])
    # guest may publish nothing, so it has no marker: its target left before sync's did.
    time.sleep(0.2)
    assert robot.issuers(KEYS.robot_target) == ["sync"]
    assert witness.issuers(KEYS.robot_target) == ["sync"]


# -- (c) EMG is personal data: only listed users read it -----------------------------------------
def test_only_listed_users_may_read_raw_emg(sessions):
    readers = {
        name: Inbox(sessions(name), name).watch(KEYS.emg_raw, EmgFrame)
        for name in ("emg", "viewer", "recorder")
    }
    # kinematics runs on the same host and may read commands (the marker), but not EMG.
    kinematics = (
        Inbox(sessions("kinematics"), "kinematics")
        .watch(KEYS.emg_raw, EmgFrame)
        .watch(KEYS.command, Command)
    )
    guest = Inbox(sessions(GUEST), GUEST).watch(KEYS.emg_raw, EmgFrame)
    ingest = Bus(sessions("ingest"), "ingest")
    _settle_subscriptions()

    pub = ingest.publisher(KEYS.emg_raw)
    for seq in range(3):
        pub.put(_emg("ingest", seq))
    ingest.publisher(KEYS.command).put(_cmd("ingest-marker"))

    for name, inbox in readers.items():
        assert _wait(lambda inbox=inbox: len(inbox.issuers(KEYS.emg_raw)) == 3), name
    assert _wait(lambda: kinematics.issuers(KEYS.command) == ["ingest-marker"])
    assert kinematics.issuers(KEYS.emg_raw) == []
    assert guest.issuers(KEYS.emg_raw) == []


def test_only_ingest_may_publish_sensor_data(sessions):
    emg = Inbox(sessions("emg"), "emg").watch(KEYS.emg_raw, EmgFrame)
    # The recorder reads the whole session; the emg service reads no commands,
    # so it sees the marker.
    witness = (
        Inbox(sessions("recorder"), "recorder")
        .watch(KEYS.emg_raw, EmgFrame)
        .watch(KEYS.command, Command)
    )
    forger = Bus(sessions("operator"), "operator")  # may publish commands, not EMG
    _settle_subscriptions()
    forger.publisher(KEYS.emg_raw).put(_emg("operator"))
    forger.publisher(KEYS.command).put(
        _cmd("operator-marker")
    )  # behind the denied frame, same link
    assert _wait(lambda: witness.issuers(KEYS.command) == ["operator-marker"])
    assert emg.issuers(KEYS.emg_raw) == [] and witness.issuers(KEYS.emg_raw) == []


# -- (d) the real paths, with the real service lifecycle -----------------------------------------
def test_services_declare_liveliness_and_publish_their_own_stats(router, sessions):
    alive: list[str] = []
    watcher = sessions("operator")
    watcher.liveliness().declare_subscriber(
        KEYS.alive_all,
        lambda s: alive.append(str(s.key_expr)) if s.kind == zenoh.SampleKind.PUT else None,
        history=True,
    )
    monitor = Inbox(watcher, "operator").watch(KEYS.stats_all, ServiceStats)
    with ServiceContext("sync", router.config("sync"), KEYS.session, install_signals=False) as ctx:
        ctx.ready()  # the token means "subscriptions in place", declared by the service when it is
        assert _wait(lambda: KEYS.alive("sync") in alive)

        # A liveliness query is allowed too. Polled: right after a token appears, a query can come
        # back empty, with or without access control (zenoh 1.10.2, observed).
        def queried() -> list[str]:
            return [
                str(r.ok.key_expr)
                for r in watcher.liveliness().get(KEYS.alive_all, timeout=2.0)
                if r.ok
            ]

        assert _wait(lambda: KEYS.alive("sync") in queried())
        assert _wait(lambda: KEYS.stats("sync") in monitor.got)
        # sync may not impersonate robot's stats.
        ctx.bus.publisher(KEYS.stats("robot")).put(monitor.got[KEYS.stats("sync")][0])
        seen = len(monitor.got[KEYS.stats("sync")])
        assert _wait(lambda: len(monitor.got.get(KEYS.stats("sync"), [])) > seen)
        assert KEYS.stats("robot") not in monitor.got


def test_a_token_under_another_name_is_denied(sessions):
    alive: list[str] = []
    watcher = sessions("operator")
    watcher.liveliness().declare_subscriber(
        KEYS.alive_all, lambda s: alive.append(str(s.key_expr)), history=True
    )
    viewer = sessions("viewer")
    viewer.liveliness().declare_token(KEYS.alive("robot"))  # pretend the robot is up
    viewer.liveliness().declare_token(KEYS.alive("viewer"))
    assert _wait(lambda: KEYS.alive("viewer") in alive)
    time.sleep(0.2)
    assert KEYS.alive("robot") not in alive


def test_sync_watches_the_robots_token_and_no_other(router, sessions):
    # The real sync node: when the robot's token goes it opens the clutch (before a restarted robot
    # could follow the old engagement). Its user may watch alive/robot, not the other services.
    seen: list[tuple[str, bool]] = []
    as_sync = sessions("sync")
    for service in ("emg", "robot"):
        as_sync.liveliness().declare_subscriber(
            KEYS.alive(service),
            lambda s: seen.append((str(s.key_expr), s.kind == zenoh.SampleKind.PUT)),
        )
    monitor: list[str] = []
    sessions("operator").liveliness().declare_subscriber(
        KEYS.alive("emg"), lambda s: monitor.append(str(s.key_expr))
    )
    with ServiceContext("sync", router.config("sync"), KEYS.session, install_signals=False) as ctx:
        node = SyncNode(ctx, Synchroniser(make_smoother("best", 1.0, 10)))
        _settle_subscriptions()
        sessions("emg").liveliness().declare_token(KEYS.alive("emg"))
        assert _wait(
            lambda: KEYS.alive("emg") in monitor
        )  # the token exists, for those who may see it
        robot_token = sessions("robot").liveliness().declare_token(KEYS.alive("robot"))
        assert _wait(lambda: (KEYS.alive("robot"), True) in seen)
        assert node.sync.counts["commands"] == 0
        robot_token.undeclare()
        assert _wait(lambda: (KEYS.alive("robot"), False) in seen)
        assert _wait(lambda: node.sync.counts["commands"] == 1)  # the DISENGAGE of "robot lost"
    time.sleep(0.2)
    assert all(key != KEYS.alive("emg") for key, _ in seen)


def test_increments_and_grip_reach_sync(sessions):
    sync = (
        Inbox(sessions("sync"), "sync")
        .watch(KEYS.arm_increment, ArmIncrement)
        .watch(KEYS.grip, GripState)
    )
    kin, emg = Bus(sessions("kinematics"), "kinematics"), Bus(sessions("emg"), "emg")
    _settle_subscriptions()
    q = (1.0, 0.0, 0.0, 0.0)
    kin.publisher(KEYS.arm_increment).put(
        ArmIncrement(
            session="kinematics",
            seq=0,
            source_ts_ns=1,
            delta_p_m=(0, 0, 0),
            delta_q=q,
            wrist_position_m=(0.3, 0, 0),
            forearm_quaternion=q,
            prev_seq=-1,
        )
    )
    emg.publisher(KEYS.grip).put(
        GripState(session="emg", seq=0, source_ts_ns=1, probability=0.9, closed=True)
    )
    assert _wait(
        lambda: (
            sync.issuers(KEYS.arm_increment) == ["kinematics"]
            and sync.issuers(KEYS.grip) == ["emg"]
        )
    )


# -- TLS between hosts -----------------------------------------------------------------------------
def test_tls_router_accepts_clients_that_trust_its_ca(tmp_path):
    certs = tmp_path / "certs"
    subprocess.run(
        ["sh", str(policy.HERE / "make_test_certs.sh"), str(certs), "localhost"],
        check=True,
        capture_output=True,
    )
    router = _start(tmp_path, proto="tls", tls_dir=str(certs))
    opened = []
    try:
        robot_s = router.open("robot", tls_dir=str(certs))
        sync_s = router.open("sync", tls_dir=str(certs))
        opened += [robot_s, sync_s]
        robot = Inbox(robot_s, "robot").watch(KEYS.robot_target, RobotTarget)
        _settle_subscriptions()
        Bus(sync_s, "sync").publisher(KEYS.robot_target).put(_target("sync"))
        assert _wait(lambda: robot.issuers(KEYS.robot_target) == ["sync"])
        # A client that does not trust the CA cannot connect, even with the right password.
        other_ca = tmp_path / "other"
        subprocess.run(
            ["sh", str(policy.HERE / "make_test_certs.sh"), str(other_ca), "localhost"],
            check=True,
            capture_output=True,
        )
        with pytest.raises(zenoh.ZError):
            router.open("robot", tls_dir=str(other_ca))
    finally:
        for s in opened:
            s.close()
        router.stop()
