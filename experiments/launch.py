"""Launching the three real processes on loopback (the demo and the integration tests), and stopping them by PID."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from shared.errors import PlbmError
from shared.process import STACKS_SIGNAL


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Proc:
    """A started process with its log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log: Path

    def text(self) -> str:
        """What it has printed so far."""
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def wait_for(self, needle: str, timeout_s: float) -> None:
        """Block until its log contains `needle`; raise if it exits or the time runs out."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if needle in self.text():
                return
            if self.popen.poll() is not None:
                raise PlbmError(f"{self.name} exited with {self.popen.returncode} before '{needle}':\n{self.text()}")
            time.sleep(0.05)
        raise PlbmError(f"{self.name} did not print '{needle}' within {timeout_s} s:\n{self.text()}")

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGINT, then SIGKILL by PID if it has not exited within `timeout_s` (having first asked it to write its
        threads' stacks to its log, so the hang can be found); returns the exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                if STACKS_SIGNAL is not None:
                    self.popen.send_signal(STACKS_SIGNAL)
                    try:
                        self.popen.wait(1.0)
                    except subprocess.TimeoutExpired:
                        pass
                if self.popen.poll() is None:
                    os.kill(self.popen.pid, signal.SIGKILL)
                    self.popen.wait(5.0)
        return int(self.popen.returncode)


@dataclass
class Launcher:
    """Starts processes (our console scripts, by module) and guarantees they are stopped."""

    out: Path
    procs: list[Proc] = field(default_factory=list)

    def start(self, name: str, module: str, *args: str) -> Proc:
        """Run `python -m module args...` with its output in `<out>/<name>.log`."""
        self.out.mkdir(parents=True, exist_ok=True)
        log = self.out / f"{name}.log"
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONUNBUFFERED": "1"}
        with log.open("wb") as f:
            popen = subprocess.Popen([sys.executable, "-m", module, *args], stdout=f, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env)
        proc = Proc(name, popen, log)
        self.procs.append(proc)
        return proc

    def start_robot(self, endpoint: str, *extra: str) -> Proc:
        """A robot listening on `endpoint`, recording nothing, its summary in `<out>/summary.json`; returned once it
        listens."""
        robot = self.start("robot", "robot_server.main", "--zenoh.listen", endpoint, "--out", str(self.out),
                           "--rerun", "off", "--associator", str(self.out / "assoc.npz"),
                           "--summary", str(self.out / "summary.json"), *extra)
        robot.wait_for("robot: listening", 60)
        return robot

    def stop_all(self) -> dict[str, int]:
        """Stop every process still running (the last started first)."""
        return {p.name: p.stop() for p in reversed(self.procs)}


@contextmanager
def launched(out: Path) -> Iterator[Launcher]:
    """A launcher whose processes are stopped on exit, even when the body fails."""
    launcher = Launcher(out)
    try:
        yield launcher
    finally:
        for p in reversed(launcher.procs):
            if p.popen.poll() is None:
                p.stop(timeout_s=10.0)
