"""rerun's web viewer as a child process of a live page (the robot's, the operator's), bound to one address and
stopped by PID."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import quote


class RerunWebServer:
    """rerun's web viewer and its data server as a child process bound to one address (`rerun --serve-web --bind`):
    rerun 0.41's SDK serves the viewer's files on every interface, its CLI takes an address (rerun-io/rerun#5882).

    The child runs with a rerun configuration of its own in which usage analytics are off, writes its output to
    `log_path`, dies with this process (PR_SET_PDEATHSIG), and is stopped by PID in `close`.
    """

    def __init__(self, host: str, port: int, log_path: Path, memory: str = "256MiB", timeout_s: float = 60.0) -> None:
        from shared.errors import ConfigError

        self.host, self.port = host, port
        self.grpc_uri = f"rerun+http://{host}:{port + 1}/proxy"
        self.url = f"http://{host}:{port}/?url={quote(self.grpc_uri, safe='')}"
        config = log_path.parent / "rerun-config"
        config.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "XDG_CONFIG_HOME": str(config)}
        cli = rerun_cli()
        subprocess.run([*cli, "analytics", "disable"], env=env, capture_output=True, timeout=timeout_s, check=False)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with log_path.open("wb") as log:
            self.proc = subprocess.Popen(
                [*cli, "--serve-web", "--bind", host, "--port", str(port + 1), "--web-viewer-port", str(port),
                 "--newest-first", "--server-memory-limit", memory], env=env, stdout=log, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise ConfigError(f"the live view could not start on {host}:{port} (exit {self.proc.returncode}; "
                                  f"is the port free? its log: {log_path})")
            try:
                with socket.create_connection((host, port + 1), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.1)
        self.close()
        raise ConfigError(f"the live view did not listen on {host}:{port + 1} within {timeout_s:g} s (log: {log_path})")

    def close(self) -> None:
        """Stop the child (SIGTERM, then SIGKILL by PID)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


def rerun_cli() -> list[str]:
    """The command of rerun's CLI: its binary itself where the wheel has one (as `python -m rerun_cli` finds it, with
    its RERUN_CLI_PATH override), so the child we stop by PID, and that dies with us, is the server; `python -m
    rerun_cli` runs the binary as a grandchild, which outlived a killed parent."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    binary = os.environ.get("RERUN_CLI_PATH") or (
        str(Path(spec.origin).parent / "rerun") if spec is not None and spec.origin else "")
    return [binary] if binary and os.access(binary, os.X_OK) else [sys.executable, "-m", "rerun_cli"]


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux prctl PR_SET_PDEATHSIG)."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)
    except OSError:  # not Linux: the child is still stopped by close()
        pass
