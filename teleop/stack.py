"""Start, watch and stop a local stack: a zenoh router and every service as its own process.

Used by ``teleop up``, the benchmarks and the integration tests, so all of them run the real
processes over a real router, exactly as a user does.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from common.net import free_tcp_port, tcp_endpoint, wait_for_tcp
from common.service import STATE_DIR_ENV
from common.zenoh_args import client_config
from schemas.keys import ALIVE_ALL_SESSIONS, SessionKeys, split_key

log = logging.getLogger("stack")

#: How long a service may take to import its libraries and declare its liveliness token [s].
START_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 5.0


@dataclass
class ServiceSpec:
    """One service process: ``python -m services.<module>`` with its own options."""

    name: str
    args: list[str] = field(default_factory=list)
    module: str | None = None  # defaults to services.<name>
    restart: bool = True  # restart it if it dies while the stack runs
    session: str | None = None  # defaults to the stack's session
    #: Services that must be alive before it starts: ``teleop up`` waits for them itself, a
    #: container waits with the service's own ``--wait-for`` (compose only orders the starts).
    after: tuple[str, ...] = ()
    ports: tuple[
        int, ...
    ] = ()  # TCP ports it serves to people (the web viewer's), published by compose

    def argv(self, endpoint: str, session: str) -> list[str]:
        module = self.module or f"services.{self.name}"
        zenoh_flags = ["-m", "client", "-e", endpoint, "--no-multicast-scouting"]
        return [sys.executable, "-m", module, *zenoh_flags, "--session", session, *self.args]

    def proc_id(self, default_session: str) -> str:
        """``name`` in the stack's own session, ``session/name`` in another one."""
        return (
            self.name if self.session in (None, default_session) else f"{self.session}/{self.name}"
        )


class Stack:
    """A router plus service processes on this host, with liveliness-based readiness."""

    def __init__(
        self,
        session: str = "default",
        port: int = 0,
        log_dir: Path | None = None,
        env: dict[str, str] | None = None,
    ):
        self.keys = SessionKeys(session)
        self.port = port or free_tcp_port()
        self.endpoint = tcp_endpoint(self.port)
        self.log_dir = log_dir
        # What a restarted service must find of its predecessor's work (e.g. calibrations): one
        # fresh directory per stack run, removed by stop().
        self.state_dir = Path(tempfile.mkdtemp(prefix="teleop-state-"))
        self.env = {
            **os.environ,
            "PYTHONUNBUFFERED": "1",
            STATE_DIR_ENV: str(self.state_dir),
            **(env or {}),
        }
        self.procs: dict[str, subprocess.Popen] = {}
        self.specs: dict[str, ServiceSpec] = {}
        self.restarts: dict[str, int] = {}
        self._alive: set[str] = set()
        self._alive_cv = threading.Condition()
        self._session: zenoh.Session | None = None
        self._watching = False

    # -- lifecycle -----------------------------------------------------------------------------
    def __enter__(self) -> Stack:
        self.start_router()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start_router(self) -> None:
        self._start_router_process()
        self._session = zenoh.open(client_config(self.endpoint))
        # Every session's tokens: one router may serve several operator/robot pairs.
        self._session.liveliness().declare_subscriber(
            ALIVE_ALL_SESSIONS, self._on_liveliness, history=True
        )
        log.info("router on %s", self.endpoint)

    def _start_router_process(self) -> None:
        argv = [
            sys.executable,
            "-m",
            "teleop.router",
            "-l",
            self.endpoint,
            "--no-multicast-scouting",
        ]
        self.procs["router"] = self._popen("router", argv)
        wait_for_tcp("127.0.0.1", self.port, timeout_s=15.0)

    def restart_router(self, down_s: float = 1.0) -> None:
        """Kill the router (SIGKILL, as if its host failed), wait ``down_s``, start it again on
        the same port. Every client session, this one included, reconnects by itself."""
        router = self.procs["router"]
        router.kill()
        router.wait()
        log.warning("router killed; restarting it in %.1f s", down_s)
        time.sleep(down_s)
        self._start_router_process()
        log.info("router on %s again", self.endpoint)

    @property
    def session(self) -> zenoh.Session:
        assert self._session is not None, "start the router first"
        return self._session

    def start(self, spec: ServiceSpec) -> str:
        """Start a service process; returns its id (``name`` or ``session/name``)."""
        pid = spec.proc_id(self.keys.session)
        self.specs[pid] = spec
        self.procs[pid] = self._popen(
            pid.replace("/", "_"), spec.argv(self.endpoint, spec.session or self.keys.session)
        )
        log.info("started %s (pid %d)", pid, self.procs[pid].pid)
        return pid

    def start_franky_sim(
        self, name: str = "franky-sim", reflex_z_min_m: float | None = None
    ) -> str:
        """A simulated Franka FR3 behind the libfranka protocol (sim/franky_server.py), serving on a
        free loopback address once this returns; that address is returned
        (the robot's ``--robot-ip``)."""
        from sim.franky_server import free_loopback_host, wait_serving

        host = free_loopback_host()
        argv = [sys.executable, "-m", "sim.franky_server", "--hostname", host]
        if reflex_z_min_m is not None:
            argv += ["--reflex-z-min", str(reflex_z_min_m)]
        self.procs[name] = self._popen(name, argv)
        wait_serving(host, self.procs[name])
        log.info("franky-sim %s on %s (pid %d)", name, host, self.procs[name].pid)
        return host

    def wait_alive(self, names: list[str], timeout_s: float = START_TIMEOUT_S) -> None:
        """Block until every named service (id as returned by ``start``) has declared its token."""
        deadline = time.monotonic() + timeout_s
        with self._alive_cv:
            while not set(names) <= self._alive:
                for name in names:
                    proc = self.procs.get(name)
                    if proc is not None and proc.poll() is not None:
                        raise RuntimeError(
                            f"service {name} exited with code {proc.returncode} "
                            f"during start-up{self._log_hint(name)}"
                        )
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    missing = sorted(set(names) - self._alive)
                    raise TimeoutError(f"services not alive after {timeout_s:.0f} s: {missing}")
                self._alive_cv.wait(min(remaining, 0.2))

    def is_alive(self, name: str) -> bool:
        with self._alive_cv:
            return name in self._alive

    def watch_once(self) -> list[str]:
        """Restart services that died (restart=True); return the names restarted."""
        restarted = []
        for name, spec in list(self.specs.items()):
            proc = self.procs[name]
            if proc.poll() is not None and spec.restart:
                self.restarts[name] = self.restarts.get(name, 0) + 1
                log.warning(
                    "%s exited with code %s; restarting (#%d)",
                    name,
                    proc.returncode,
                    self.restarts[name],
                )
                self.start(spec)
                restarted.append(name)
        return restarted

    def wait_exit(self, name: str, timeout_s: float | None = None) -> int | None:
        try:
            return self.procs[name].wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> None:
        """SIGTERM every process (services first, the router last), SIGKILL what lingers."""
        order = [n for n in self.procs if n != "router"] + (
            ["router"] if "router" in self.procs else []
        )
        if self._session is not None and "router" in order:
            try:
                self._session.close()
            except Exception:
                pass
            self._session = None
        for group in (order[:-1], order[-1:]):
            for name in group:
                proc = self.procs[name]
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            for name in group:
                proc = self.procs[name]
                try:
                    proc.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    log.warning("%s ignored SIGTERM; killing it", name)
                    proc.kill()
                    proc.wait()
        shutil.rmtree(self.state_dir, ignore_errors=True)

    # -- internal -----------------------------------------------------------------------------
    def _popen(self, name: str, argv: list[str]) -> subprocess.Popen:
        out = None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f"{name}.log", "ab")
        return subprocess.Popen(
            argv,
            stdout=out,
            stderr=subprocess.STDOUT if out else None,
            env=self.env,
            start_new_session=True,
        )

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        session, suffix = split_key(str(sample.key_expr))
        service = suffix.rsplit("/", 1)[-1]
        name = service if session == self.keys.session else f"{session}/{service}"
        with self._alive_cv:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(name)
            else:
                self._alive.discard(name)
            self._alive_cv.notify_all()

    def _log_hint(self, name: str) -> str:
        if self.log_dir is None:
            return ""
        path = self.log_dir / f"{name.replace('/', '_')}.log"
        try:
            tail = path.read_text(errors="replace").splitlines()[-15:]
        except OSError:
            return ""
        return f"; last lines of {path}:\n" + "\n".join(tail)
