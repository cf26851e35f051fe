"""docker-compose.yml, deploy/compose.secure.yml and the image, checked by reading them.

`make test-compose` runs them (deploy/test_compose.sh); here: they are what teleop/compose_gen.py
writes from ``teleop up``'s stack, every container command is a real ``teleop`` command whose
options the CLI accepts (parsed by the same click command that runs it), each zenoh configuration
a container is given exists and says what the file means it to, and the image gets every package.
"""

import re
import tomllib
from pathlib import Path

import pytest
import typer
import yaml
import zenoh

from deploy.zenoh import policy
from schemas.keys import SessionKeys
from teleop import compose_check, compose_gen
from teleop.cli import SERVICES
from teleop.up import shape_start_tcp
from tests.compose_commands import (
    parse_pipeline_command,
    pipeline_command_head,
    pipeline_containers,
)

REPO = Path(__file__).resolve().parents[2]
OPEN = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SECURE = yaml.safe_load((REPO / "deploy" / "compose.secure.yml").read_text())
COMPOSES = {"open": (OPEN, REPO), "secure": (SECURE, REPO / "deploy")}


def test_committed_compose_files_are_the_generated_ones():
    assert compose_gen.main(["--check"]) == 0, "run: python -m teleop.compose_gen"


_teleop_services = pipeline_containers


def _mounts(svc, base: Path) -> dict[str, str]:
    """Container path -> host path (relative paths resolved from the compose file's directory)."""
    out = {}
    for volume in svc.get("volumes", []):
        host, container, _mode = volume.rsplit(":", 2)
        out[container] = host if host.startswith("$") else str((base / host).resolve())
    return out


@pytest.mark.parametrize("variant", sorted(COMPOSES))
def test_every_pipeline_service_has_a_container(variant):
    compose, _ = COMPOSES[variant]
    assert set(_teleop_services(compose)) == set(SERVICES)
    assert compose["services"]["router"]["image"].startswith("eclipse/zenoh")


@pytest.mark.parametrize(
    "variant,name", [(v, n) for v in sorted(COMPOSES) for n in sorted(SERVICES)]
)
def test_container_command_parses_with_the_real_cli(variant, name):
    compose, base = COMPOSES[variant]
    svc = _teleop_services(compose)[name]
    ctx = parse_pipeline_command(svc["command"])  # raises on unknown options
    assert ctx.params["session"] == "demo"
    # The zenoh session comes from a mounted configuration, not from repeated flags.
    assert not ctx.params["connect"] and ctx.params["mode"] is None
    assert ctx.params["config"] in _mounts(svc, base)
    if variant == "open":
        conf = zenoh.Config.from_file(_mounts(svc, base)[ctx.params["config"]])
        assert conf.get_json("connect/endpoints") == '["tcp/router:7447"]'
        assert conf.get_json("mode") == '"client"'
    else:  # its own user, and the CA that signed the router's certificate
        assert ctx.params["config"] == f"/deploy/zenoh/{name}.json5"
        assert _mounts(svc, base)[ctx.params["config"]] == f"{compose_gen.SECRETS}/{name}.json5"
        assert f"{policy.TLS_DIR}/ca.pem" in _mounts(svc, base)


def test_the_robot_container_starts_where_teleop_up_starts_it():
    # Without --start-tcp the square's top corner lies past the singularity halt (README).
    command = OPEN["services"]["robot"]["command"]
    start = [float(c) for c in command[command.index("--start-tcp") + 1].split(",")]
    assert start == pytest.approx(shape_start_tcp("square"), abs=1e-4)
    ingest = OPEN["services"]["ingest"]
    assert set(ingest["depends_on"]) == {"router", *SERVICES} - {"ingest"}
    assert ingest["restart"] == "no"  # its script must not start over


def test_the_open_router_faces_this_host_only():
    router = OPEN["services"]["router"]
    assert all(p.startswith("127.0.0.1:") for p in router["ports"])
    conf = zenoh.Config.from_file(_mounts(router, REPO)["/deploy/zenoh/router.json5"])
    assert conf.get_json("mode") == '"router"'
    for name, svc in OPEN["services"].items():
        assert all(p.startswith("127.0.0.1:") for p in svc.get("ports", [])), name


def test_the_secure_router_lets_a_container_watch_the_services_it_waits_for():
    # `--wait-for` is a liveliness query: denied, the operator waits forever and never engages
    keys = SessionKeys(compose_check.DEMO.session)
    waits = {spec.name: spec.after for spec in compose_check.DEMO.specs() if spec.after}
    assert waits
    for user, names in waits.items():
        for name in names:
            assert policy.may_subscribe(user, keys.alive(name)), (user, name)


def test_the_secure_router_uses_tls_credentials_and_the_acl():
    router = SECURE["services"]["router"]
    mounts = _mounts(router, REPO / "deploy")
    conf = zenoh.Config.from_file(mounts["/deploy/zenoh/router.json5"])
    assert mounts["/deploy/zenoh/router.json5"] == str(REPO / "deploy/zenoh/tls/router.json5")
    assert conf.get_json("access_control/enabled") == "true"
    assert conf.get_json("listen/endpoints") == '["tls/[::]:7447"]'
    dictionary = conf.get_json("transport/auth/usrpwd/dictionary_file").strip('"')
    assert mounts[dictionary] == f"{compose_gen.SECRETS}/credentials.txt"
    for key in ("root_ca_certificate", "listen_certificate", "listen_private_key"):
        assert conf.get_json(f"transport/link/tls/{key}").strip('"') in mounts, key
    # the secrets come from the host, never the image or the repository
    assert not any(
        host.startswith(str(REPO))
        for c, host in mounts.items()
        if c != "/deploy/zenoh/router.json5"
    )


def test_opt_in_containers_run_real_teleop_commands():
    from teleop.cli import app

    group = typer.main.get_command(app)
    others = {
        name: svc
        for name, svc in OPEN["services"].items()
        if name != "router"
        and not pipeline_command_head(svc["command"])
        and "entrypoint" not in svc
    }
    assert others, "the idle-poll container went missing"
    for name, svc in others.items():
        command, *args = svc["command"]
        cmd = group.get_command(group.make_context("teleop", [command]), command)
        assert cmd is not None, f"container {name}: no teleop command {command!r}"
        cmd.make_context(f"teleop {command}", list(args))  # raises on unknown options
        assert svc.get("profiles"), (
            f"container {name} is not a pipeline service: it must be opt-in (a profile)"
        )
    # the pollers' SCHED_IDLE counts only inside their own cgroup (teleop/idle_poll.py)
    assert OPEN["services"]["idle-poll"]["cpu_shares"] == 2


def test_the_router_override_runs_teleop_router_from_our_image():
    router = yaml.safe_load((REPO / "deploy" / "compose.router-image.yml").read_text())["services"][
        "router"
    ]
    assert router["image"] == OPEN["services"]["robot"]["image"]
    command, *args = router["command"]
    assert command == "router" and args == ["-c", "/deploy/zenoh/router.json5"]


def test_the_image_gets_every_top_level_package():
    text = (REPO / "deploy" / "Dockerfile").read_text()
    for src in re.findall(r"^COPY\s+(.+?)\s+\S+$", text, flags=re.M):
        for path in src.split():
            assert (REPO / path).exists(), f"Dockerfile copies missing {path}"
    allowed = {
        line[1:]
        for line in (REPO / ".dockerignore").read_text().splitlines()
        if line.startswith("!")
    }
    # what pyproject.toml installs, by its top-level directories ("services*" -> services)
    include = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"
    ]["find"]["include"]
    packages = {pattern.rstrip("*").split(".")[0] for pattern in include}
    assert packages and packages <= allowed, f"add to .dockerignore: {sorted(packages - allowed)}"
    assert "deploy" in allowed and "out" not in allowed and "tests" not in allowed


def _report(faults=None, **robot):
    """A ``teleop status --json`` report of the demo stack, every service healthy unless told."""
    services = {
        name: {"alive": True, "stats_age_s": 0.5, "status": "", "status_fault": False}
        for name in SERVICES
    }
    for name, counts in (faults or {}).items():
        services[name]["fault_counters"] = counts
    for s in services.values():
        s.setdefault("fault_counters", {})
    return {
        "services": services,
        "robot": {"status": "OK", "engaged": True, "fault": False, **robot},
        "problems": [],
    }


def test_what_keeps_the_stack_from_settling():
    expected = compose_check.services()
    assert set(expected) == set(SERVICES)
    assert compose_check.problems(_report(), expected) == []
    assert compose_check.problems(_report(status="SPEED_LIMITED"), expected) == []
    assert compose_check.problems(_report(engaged=False, status="NOT_ENGAGED"), expected) == [
        "robot: not engaged",
        "robot: status NOT_ENGAGED",
    ]
    assert compose_check.problems(_report(status="SINGULARITY_HALT"), expected) == [
        "robot: status SINGULARITY_HALT"
    ]
    report = _report()
    report["services"]["emg"]["stats_age_s"] = 10.0
    report["services"]["kinematics"].update(status="STALE_INPUT", status_fault=True)
    assert compose_check.problems(report, expected) == [
        "emg: not alive and reporting",
        "kinematics: status STALE_INPUT",
    ]
    del report["services"]["viewer"]
    assert "viewer: not alive and reporting" in compose_check.problems(report, expected)
    report = _report()
    report["robot"] = None
    assert compose_check.problems(report, expected) == ["robot: no state received"]


def _run(judge, reports, dt_s=1.0):
    """Steps ``judge`` through ``reports`` one per ``dt_s``; the verdict, or None (undecided)."""
    for i, report in enumerate(reports):
        if (verdict := judge.step(report, (i + 1) * dt_s)) is not None:
            return verdict
    return None


def test_the_compose_verdict_judges_a_settled_stack():
    startup = {"robot": {"targets_dropped_stale": 310}, "kinematics": {"dropped_unpaired": 26}}
    settling = [_report(engaged=False, status="NOT_ENGAGED", faults=startup)] * 5
    steady = [_report(faults=startup)] * 30

    # start-up counts alone do not fail it: what counts is their increase once settled
    judge = compose_check.Judge(compose_check.services(), timeout_s=60, hold_s=20)
    passed, what, found = _run(judge, settling + steady)
    assert passed and found == [] and judge.settled_s == 6 and judge.baseline_s == 7
    assert judge.final(0, _report(faults=startup))[0]

    # counts rising in steady state fail, however few
    rising = _report(faults={**startup, "robot": {"targets_dropped_stale": 311}})
    judge = compose_check.Judge(compose_check.services(), timeout_s=60, hold_s=20)
    passed, what, found = _run(judge, settling + steady[:10] + [rising] + steady)
    assert not passed and found == ["robot: targets_dropped_stale rose from 310 to 311"]
    assert "steady state" in what
    judge = compose_check.Judge(compose_check.services(), timeout_s=60, hold_s=20)
    _run(judge, settling + steady)
    assert not judge.final(0, rising)[0]

    # a new kind of fault after the baseline is a rise from 0
    more = _report(faults={**startup, "sync": {"increments_dropped_late": 1}})
    judge = compose_check.Judge(compose_check.services(), timeout_s=60, hold_s=20)
    passed, _, found = _run(judge, settling + steady[:3] + [more])
    assert not passed and found == ["sync: increments_dropped_late rose from 0 to 1"]


def test_the_compose_verdict_fails_a_broken_stack():
    services = compose_check.services()
    settled = [_report()] * 3

    def verdict(reports, timeout_s=60):
        return _run(compose_check.Judge(services, timeout_s=timeout_s, hold_s=20), reports)

    # never engaged: not settled when the time is up (undecided before it)
    never = [_report(engaged=False, status="NOT_ENGAGED")] * 11
    assert verdict(never[:5], timeout_s=10) is None
    passed, what, found = verdict(never, timeout_s=10)
    assert not passed and "not settled after 11 s" in what and "robot: not engaged" in found
    # a service that dies, a robot that disengages or faults, a fault status: fail at once
    dead = _report()
    dead["services"]["emg"]["alive"] = False
    stale = _report()
    stale["services"]["kinematics"].update(status="STALE_INPUT", status_fault=True)
    for bad, why in (
        (dead, "emg: not alive and reporting"),
        (_report(engaged=False, status="NOT_ENGAGED"), "robot: not engaged"),
        (_report(status="STALE_TARGET", fault=True), "robot: status STALE_TARGET"),
        (stale, "kinematics: status STALE_INPUT"),
        (None, "no report"),
    ):
        passed, what, found = verdict(settled + [bad] + settled * 10)
        assert not passed and why in found and "unhealthy at 4 s" in what, why
    # the real teleop status failing after the window fails the check
    judge = compose_check.Judge(services, timeout_s=60, hold_s=2)
    assert _run(judge, settled * 3)[0]
    assert not judge.final(1, _report())[0]
    assert not judge.final(0, None)[0]
    # a verdict over no service is no verdict
    with pytest.raises(ValueError):
        compose_check.Judge([], timeout_s=60, hold_s=20)


def test_the_check_parses_zenoh_flags_as_teleop_does():
    conf = compose_check.zenoh_config(
        ["-m", "client", "-e", "tcp/127.0.0.1:7447", "--no-multicast-scouting"]
    )
    assert conf.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert conf.get_json("mode") == '"client"'


def test_the_franka_profile_runs_the_robot_on_the_arm_or_on_franky_sim():
    from sim.franky_server import main

    sim = OPEN["services"]["franky-sim"]
    assert sim["entrypoint"] == ["python", "-m", "sim.franky_server"] and sim["profiles"] == [
        "franka"
    ]
    with pytest.raises(SystemExit):  # argparse: --help exits after parsing what came before it
        main([*sim["command"], "--help"])
    robot = OPEN["services"]["robot-franka"]
    ctx = parse_pipeline_command(robot["command"])  # raises on unknown options
    assert ctx.params["backend"] == "franka" and robot["network_mode"] == "host"
    assert ctx.params["connect"] == [
        "tcp/127.0.0.1:7447"
    ]  # the router's port published on the host
    assert ctx.params["robot_ip"].endswith(
        sim["command"][sim["command"].index("--hostname") + 1] + "}"
    )
