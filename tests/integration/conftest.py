"""Integration tests run the real processes on free loopback ports and always stop them."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from experiments.launch import free_port, launched
from shared.wire import decode_state
from shared.zenoh_config import EPHEMERAL_LOOPBACK, ZenohArgs, build_config


@pytest.fixture
def launcher(tmp_path):
    with launched(tmp_path) as launcher:
        yield launcher


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


class StateWatcher:
    """Records the robot's published states with their arrival times."""

    def __init__(self, session: Any, key: str) -> None:
        self.states: list[tuple[float, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: Any) -> None:
        with self._lock:
            self.states.append((time.monotonic(), decode_state(sample.payload.to_bytes())))

    def snapshot(self) -> list[tuple[float, dict[str, Any]]]:
        with self._lock:
            return list(self.states)

    def wait(self, pred, timeout_s: float) -> tuple[float, dict[str, Any]] | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, s in self.snapshot():
                if pred(t, s):
                    return t, s
            time.sleep(0.05)
        return None


@pytest.fixture
def connect(endpoint) -> Iterator[Any]:
    """Open a test-side Zenoh peer to the robot's endpoint (multicast scouting off); call it once the robot listens."""
    import zenoh

    sessions = []

    def open_session() -> Any:
        conf = build_config(ZenohArgs(), default_listen=[EPHEMERAL_LOOPBACK], default_connect=[endpoint])
        sessions.append(zenoh.open(conf))
        return sessions[-1]

    yield open_session
    for s in sessions:
        s.close()


def wait_matching(publisher: Any, timeout_s: float = 10.0) -> None:
    """Block until someone subscribes to what `publisher` puts."""
    deadline = time.monotonic() + timeout_s
    while not publisher.matching_status.matching:
        if time.monotonic() > deadline:
            raise TimeoutError("no subscriber matched the publisher")
        time.sleep(0.05)
