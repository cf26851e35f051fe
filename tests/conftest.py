"""Shared fixtures: a real zenoh router subprocess on a free loopback port, and client sessions."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from common.net import free_tcp_port, tcp_endpoint, wait_for_tcp
from common.zenoh_args import client_config

REPO = Path(__file__).resolve().parents[1]


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "netns: needs root and iproute2; creates network namespaces (two hosts)"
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
