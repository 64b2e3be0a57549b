"""Headless Chromium driven through the DevTools protocol (websocket-client): open a page, take screenshots."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import time
import urllib.request
from contextlib import contextmanager
from itertools import count
from pathlib import Path
from typing import Any

from experiments.launch import free_port

CHROMIUM_FLAGS = ("--headless=new", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--no-sandbox",
                  "--no-first-run", "--no-default-browser-check", "--disable-gpu-sandbox", "--window-size=1600,1000",
                  "--disable-background-timer-throttling", "--disable-renderer-backgrounding")


def chromium() -> str | None:
    """The Chromium executable on PATH, if any."""
    return next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")) if p), None)


class Page:
    """One tab, spoken to over its DevTools websocket."""

    def __init__(self, ws_url: str) -> None:
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=60, suppress_origin=True)
        self.ids = count(1)

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """Send one command and wait for its answer (events in between are skipped)."""
        msg_id = next(self.ids)
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return dict(reply.get("result", {}))

    def screenshot(self, path: Path) -> bytes:
        """A PNG of the page, also written to `path`."""
        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        path.write_bytes(data)
        return data

    def title(self) -> str:
        """The document's title."""
        return str(self.call("Runtime.evaluate", expression="document.title", returnByValue=True)["result"]
                   .get("value", ""))

    def close(self) -> None:
        """Close the socket."""
        self.ws.close()


@contextmanager
def browser(profile: Path):
    """A headless Chromium with remote debugging on a free loopback port, stopped by PID afterwards."""
    exe = chromium()
    assert exe is not None, "chromium is not installed (make test installs it with apt)"
    port = free_port()
    proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, f"--remote-debugging-port={port}",
                             "--remote-debugging-address=127.0.0.1", f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        targets: list[dict[str, Any]] = []
        while time.monotonic() < deadline and not targets:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    targets = [t for t in json.loads(r.read()) if t.get("type") == "page"]
            except OSError:
                time.sleep(0.3)
        assert targets, "chromium's DevTools endpoint did not come up"
        page = Page(targets[0]["webSocketDebuggerUrl"])
        try:
            yield page
        finally:
            page.close()
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
