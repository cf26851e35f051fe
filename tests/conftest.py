"""Shared fixtures: a real zenoh router subprocess on a free loopback port, and client sessions.

The suite's two kinds, by folder: ``tests/unit`` (pure logic, in this process, fast: ``make
test-fast``) and ``tests/integration`` (processes, a real router or sessions, franky-sim, a
browser, network namespaces, long simulations). Every test under ``tests/integration`` carries the
``integration`` marker, so ``-m "not integration"`` selects what ``tests/unit`` holds. ``tests`` is
a package: the helpers beside this file import as ``tests.waiting``, a test module's as
``tests.unit.test_x``, whichever folder the importer is in."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from common.net import free_tcp_port, tcp_endpoint, wait_for_tcp
from common.zenoh_args import client_config

REPO = Path(__file__).resolve().parents[1]
KINDS = {"unit": REPO / "tests" / "unit", "integration": REPO / "tests" / "integration"}


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "netns: needs root and iproute2; creates network namespaces (two hosts)"
    )


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config, items):
    """Mark every test under tests/integration ``integration``; refuse a test module outside the
    two folders, or a unit test marked integration (either would make ``-m "not integration"``
    and ``tests/unit`` select different tests)."""
    misplaced = []
    for item in items:
        if KINDS["integration"] in item.path.parents:
            item.add_marker(pytest.mark.integration)
        elif KINDS["unit"] not in item.path.parents:
            misplaced.append(f"{item.nodeid}: not under tests/unit or tests/integration")
        elif item.get_closest_marker("integration"):
            misplaced.append(f"{item.nodeid}: marked integration but under tests/unit")
    if misplaced:
        raise pytest.UsageError(
            "\n".join([*misplaced, "git mv each to the folder of its kind (see tests/conftest.py)"])
        )


def shared_dir() -> Path:
    """The read-only shared/ folder beside the repository (CI lays it there too)."""
    for candidate in (REPO.parent / "shared", Path("/work/shared")):
        if candidate.is_dir():
            return candidate
    pytest.skip("shared/ (real EMG recordings, paper) is not beside the repository")


@pytest.fixture
def router_endpoint():
    """A real zenoh router (``python -m teleop.router``) for one test; yields its endpoint."""
    port = free_tcp_port()
    endpoint = tcp_endpoint(port)
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop.router", "-l", endpoint, "--no-multicast-scouting"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_for_tcp("127.0.0.1", port, timeout_s=15)
        yield endpoint
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.fixture
def zsession(router_endpoint):
    """A zenoh client session connected to the test's router."""
    session = zenoh.open(client_config(router_endpoint))
    yield session
    session.close()
