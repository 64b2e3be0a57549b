"""The live page in a real browser: the robot serves rerun's web viewer; headless Chromium (DevTools protocol) opens
the URL it prints and must show the running session, not a blank or loading page. The screenshot stays in the test's
folder (tmp_path/view.png) for a person to look at."""

from __future__ import annotations

import re
import socket
import time

import numpy as np
import pytest

from experiments.launch import free_port
from tests.integration.devtools import browser, chromium

pytestmark = pytest.mark.integration


def _port_pair() -> int:
    """A free port whose next port is free too (the page, then the data stream)."""
    for _ in range(50):
        p = free_port()
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", p + 1))
                return p
            except OSError:
                continue
    raise RuntimeError("no two free ports in a row")


def _servers_on(port: int) -> list[int]:
    """PIDs of live view servers of this port still running (their command line names it)."""
    from pathlib import Path

    pids = []
    for proc in Path("/proc").iterdir():
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"--serve-web" in cmd and str(port).encode() in cmd:
            pids.append(int(proc.name))
    return pids


def _listen_addresses(port: int) -> set[str]:
    """The local addresses that listen on a TCP port (Linux /proc/net/tcp: hex address, state 0A)."""
    out = set()
    for line in open("/proc/net/tcp").read().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, hex_port = local.split(":")
        if state == "0A" and int(hex_port, 16) == port:
            out.add(".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def _live_pixels(png: bytes) -> tuple[int, int]:
    """Pixels of the table's wood and of the robot's blue shell: neither is on a blank or loading page."""
    import cv2

    decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None, "the screenshot is no image"
    im = decoded[:, :, ::-1].astype(int)
    r, g, b = im[..., 0], im[..., 1], im[..., 2]
    wood = (r > 100) & (g > 60) & (g < 125) & (b < 80) & (r - b > 50)
    blue = (b > r + 40) & (b > 120)
    return int(wood.sum()), int(blue.sum())


def _wait_for_page(url: str, profile, shot, enough) -> tuple[int, int]:
    """Open `url` in headless Chromium; screenshots every 5 s until `enough(counts)` (or 120 s) and the last counts."""
    with browser(profile) as page:
        page.call("Page.enable")
        page.call("Page.navigate", url=url)
        deadline = time.monotonic() + 120  # the viewer's wasm takes a while on two cores
        seen = (0, 0)
        while time.monotonic() < deadline:
            time.sleep(5)
            seen = enough.counts(page.screenshot(shot))
            if enough(seen):
                break
        assert "Rerun" in page.title(), page.title()
    return seen


class Enough:
    """Pixel counts of two colours in a screenshot, and whether both reach their minimum."""

    def __init__(self, counts, minimum: tuple[int, int]) -> None:
        self.counts, self.minimum = counts, minimum

    def __call__(self, seen: tuple[int, int]) -> bool:
        return seen[0] > self.minimum[0] and seen[1] > self.minimum[1]


def test_the_live_page_shows_the_running_session(launcher, tmp_path):
    pytest.importorskip("websocket")
    assert chromium() is not None, "chromium is missing: make test installs it (apt-get install chromium)"
    port = _port_pair()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot = launcher.start("robot", "robot_server.main", "--view", "web", "--view-port", str(port),
                           "--zenoh.listen", endpoint, "--out", str(tmp_path), "--associator",
                           str(tmp_path / "assoc.npz"), "--summary", str(tmp_path / "summary.json"),
                           "--duration-s", "150")
    robot.wait_for("live view at", 60)
    url = re.search(r"live view at (\S+)", robot.text()).group(1)
    assert url.startswith(f"http://127.0.0.1:{port}/?url=")
    assert _listen_addresses(port) == _listen_addresses(port + 1) == {"127.0.0.1"}  # the page and its data: loopback
    launcher.start("operator", "operator_client.main", "--zenoh.connect", endpoint, "--no-keyboard",
                   "--duration-s", "140")
    shot = tmp_path / "view.png"
    enough = Enough(_live_pixels, (3000, 1000))
    seen = _wait_for_page(url, tmp_path / "chromium", shot, enough)
    assert enough(seen), f"the page shows no live robot (wood, blue pixels: {seen}); see {shot}"
    assert robot.stop(60) == 0
    assert _servers_on(port) == []  # the page's server went with the robot
    assert (tmp_path / "session.rrd").stat().st_size > 10_000  # the recording goes on beside the page


def test_the_operator_page_shows_the_camera_and_the_tracked_skeleton(launcher, tmp_path):
    pytest.importorskip("websocket")
    pytest.importorskip("mediapipe")
    assert chromium() is not None, "chromium is missing: make test installs it (apt-get install chromium)"
    from tests.conftest import REPO

    port = _port_pair()
    clip = REPO / "tests" / "data" / "video" / "singer_seated_640x360.mp4"
    op = launcher.start("operator", "operator_client.main", "--zenoh.listen", f"tcp/127.0.0.1:{free_port()}",
                        "--no-keyboard", "--duration-s", "120", "--skeleton", f"video:{clip}", "--loop",
                        "--view", "web", "--view-port", str(port))
    op.wait_for("live view at", 60)
    url = re.search(r"live view at (\S+)", op.text()).group(1)
    shot = tmp_path / "operator_view.png"
    import cv2

    def seen(png: bytes) -> tuple[int, int]:
        decoded = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert decoded is not None, "the screenshot is no image"
        im = decoded[:, :, ::-1].astype(int)
        r, g, b = im[..., 0], im[..., 1], im[..., 2]
        maroon = (r > 110) & (g < 70) & (b < 100) & (r - g > 60)  # her sari and the carpet, in the camera image
        green = (g > 180) & (r < 120) & (b < 120)  # the left arm's bones drawn over it
        return int(maroon.sum()), int(green.sum())

    enough = Enough(seen, (3000, 30))
    found = _wait_for_page(url, tmp_path / "chromium", shot, enough)
    assert enough(found), f"no camera image with a skeleton on the page {found}; see {shot}"
    assert op.stop() == 0
    assert _servers_on(port) == []
