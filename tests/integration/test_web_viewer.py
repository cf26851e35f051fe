"""`teleop view --web`: rerun's web viewer, loaded in headless Chromium, shows the robot in 3D."""

import itertools
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from common.bus import Bus
from common.net import free_tcp_port, wait_for_tcp
from common.panda import HOME_Q
from schemas.keys import SessionKeys
from schemas.messages import RobotState
from services.viewer.node import web_viewer_url
from tests.browser import chromium_path, open_page

KEYS = SessionKeys("web")
TELEOP = str(Path(sys.executable).with_name("teleop"))
#: Where the 3D view sits in a 1400x900 window with the saved blueprint
#: (left 3/5, below the top bar).
VIEW_3D = (20, 60, 820, 700)

pytestmark = pytest.mark.skipif(
    chromium_path() is None, reason="chromium is not installed (make test installs it as root)"
)


def view_3d_fractions(png: Path) -> tuple[float, float]:
    """Shares of light (background, grid) and mid-grey (shaded meshes) pixels in the 3D view."""
    grey = np.asarray(Image.open(png).convert("L").crop(VIEW_3D), dtype=float)
    return float(np.mean(grey > 200)), float(np.mean((grey > 60) & (grey < 200)))


def rendered(light: float, mid: float) -> bool:
    """A light 3D background with a grid, and the shaded arm covering a good part of it.

    The loading screen is uniformly dark, the welcome page and an empty 3D view have almost no
    mid-grey."""
    return light > 0.2 and mid > 0.05


def test_web_viewer_renders_the_robot(router_endpoint, zsession, tmp_path):
    web_port, grpc_port = free_tcp_port(), free_tcp_port()
    proc = subprocess.Popen(
        [
            TELEOP,
            "view",
            "--web",
            "--web-port",
            str(web_port),
            "--grpc-port",
            str(grpc_port),
            "-m",
            "client",
            "-e",
            router_endpoint,
            "--no-multicast-scouting",
            "--session",
            KEYS.session,
        ]
    )
    try:
        deadline = time.monotonic() + 120
        while not list(zsession.liveliness().get(KEYS.alive("viewer"))):
            assert time.monotonic() < deadline, "the viewer did not come up"
            time.sleep(0.2)
        wait_for_tcp("127.0.0.1", web_port, timeout_s=30)
        pub = Bus(zsession, "test").publisher(KEYS.robot_state)
        stop = threading.Event()

        def stream_states():  # the robot at home, 20 Hz, for as long as the browser looks
            for i in itertools.count():
                if stop.wait(0.05):
                    return
                now = time.time_ns()
                pub.put(
                    RobotState(
                        session=KEYS.session,
                        seq=i,
                        source_ts_ns=now,
                        measured_ts_ns=now,
                        joint_positions_rad=list(HOME_Q),
                        ee_position_m=(0.3, 0.0, 0.48),
                        ee_quaternion=(0, 1, 0, 0),
                        gripper_width_m=0.08,
                        status=0,
                        engaged=True,
                    )
                )

        streamer = threading.Thread(target=stream_states, daemon=True)
        streamer.start()
        try:
            png = tmp_path / "web_viewer.png"
            with open_page(web_viewer_url(web_port, grpc_port, host="127.0.0.1")) as page:
                # The wasm viewer loads, connects and renders on the CPU: look every 5 s,
                # up to 2 min.
                for _ in range(24):
                    time.sleep(5)
                    light, mid = view_3d_fractions(page.screenshot(png))
                    if rendered(light, mid):
                        break
        finally:
            stop.set()
            streamer.join()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
    assert rendered(light, mid), (light, mid, png)
