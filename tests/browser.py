"""Headless Chromium driven over the DevTools protocol, for tests that look at a page."""

from __future__ import annotations

import base64
import contextlib
import itertools
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

from websockets.sync.client import ClientConnection, connect

from common.net import free_tcp_port

#: The flags this machine needs: no sandbox as root, no network chatter (closed network), and
#: SwiftShader so WebGPU/WebGL render on the CPU.
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--window-size=1400,900",
]


def chromium_path() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Page:
    """One browser tab."""

    def __init__(self, ws: ClientConnection):
        self._ws = ws
        self._ids = itertools.count(1)

    def call(self, method: str, **params) -> dict:
        msg_id = next(self._ids)
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self._ws.recv(timeout=60))
            if reply.get("id") == msg_id:
                return reply

    def screenshot(self, out: Path) -> Path:
        out.write_bytes(
            base64.b64decode(self.call("Page.captureScreenshot", format="png")["result"]["data"])
        )
        return out


@contextlib.contextmanager
def open_page(url: str) -> Iterator[Page]:
    """Headless Chromium showing ``url``; the browser is closed on exit."""
    port = free_tcp_port()
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        proc = subprocess.Popen(
            [
                chromium_path(),
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                f"--remote-debugging-port={port}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            with connect(_page_websocket(port), max_size=64_000_000) as ws:
                page = Page(ws)
                page.call("Page.enable")
                page.call("Page.navigate", url=url)
                yield page
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except (
                subprocess.TimeoutExpired
            ):  # seen once: a headless Chromium that ignored SIGTERM for 10 s
                proc.kill()
                proc.wait()


def _page_websocket(port: int, timeout_s: float = 30.0) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=1))
            return next(t["webSocketDebuggerUrl"] for t in tabs if t["type"] == "page")
        except (OSError, StopIteration, ValueError) as exc:
            if time.monotonic() > deadline:
                raise TimeoutError("chromium's DevTools endpoint did not come up") from exc
            time.sleep(0.1)
