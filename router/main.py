"""`plbm-router`: a Zenoh router (the Python package in router mode) that a site's sessions connect to as clients.

Configured like the other processes: `--zenoh.listen`, `--zenoh.connect` (another router: a mesh of sites),
`--zenoh.zenoh-config FILE` for TLS and user/password. Multicast scouting stays off. It routes by key expression,
so each session's keys (`plbm/<session>/...`) reach only that session's processes. It says who connects and leaves
(the kind of node, its Zenoh id, where from), and how many of each kind are connected, in its status line.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.process import StopFlag, entry_point, write_json
from shared.zenoh_config import ROUTER_ENDPOINT, ZenohArgs, build_config, open_session

KINDS = ("client", "peer", "router")  # Zenoh's kinds of node, as its `WhatAmI` prints them


@dataclass
class RouterConfig:
    """The router."""

    zenoh: ZenohArgs = field(default_factory=lambda: ZenohArgs(mode="router"))
    duration_s: float | None = None  # stop after this long; None runs until SIGINT/SIGTERM
    status_every_s: float = 30.0  # one status line this often
    summary: Path | None = None  # write the exit summary here as JSON


class Connections:
    """The nodes connected to the router, by Zenoh id, from its transport events (Zenoh's threads call `opened` and
    `closed`; the status line reads `counts`)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._open: dict[str, str] = {}  # zid -> kind
        self.seen = dict.fromkeys(KINDS, 0)  # connections opened since the start, by kind
        self.peak = dict.fromkeys(KINDS, 0)  # the most connected at once, by kind

    def opened(self, zid: str, kind: str) -> None:
        with self._lock:
            self._open[zid] = kind
            self.seen[kind] = self.seen.get(kind, 0) + 1
            now = self._counts()
            self.peak[kind] = max(self.peak.get(kind, 0), now.get(kind, 0))

    def closed(self, zid: str) -> str | None:
        """Forget `zid`; the kind it had (None when it was never seen open)."""
        with self._lock:
            return self._open.pop(zid, None)

    def _counts(self) -> dict[str, int]:
        out = dict.fromkeys(KINDS, 0)
        for kind in self._open.values():
            out[kind] = out.get(kind, 0) + 1
        return out

    def counts(self) -> dict[str, int]:
        """How many nodes of each kind are connected now."""
        with self._lock:
            return self._counts()


def describe(counts: dict[str, int]) -> str:
    """'3 clients, 0 peers, 1 router'."""
    return ", ".join(f"{n} {kind}{'' if n == 1 else 's'}" for kind, n in counts.items())


def _where(info: Any, zid: Any) -> str:
    """' from tcp/1.2.3.4:5678' for the node `zid`'s link, as far as Zenoh tells."""
    try:
        dst = next((str(link.dst) for link in info.links() if link.zid == zid), None)
    except Exception:  # a detail of a log line: never worth the router
        return ""
    return "" if dst is None else f" from {dst}"


def run(cfg: RouterConfig, stop: StopFlag | None = None, log: Any = print) -> dict[str, Any]:
    """Route until stopped, saying who connects and leaves; returns how long it ran and who connected."""
    import zenoh

    stop = stop if stop is not None else StopFlag()
    conf = build_config(cfg.zenoh, default_listen=[ROUTER_ENDPOINT], default_connect=[])
    connections = Connections()
    t0 = time.monotonic()
    with open_session(conf) as session:
        info = session.info

        def on_transport(event: Any) -> None:
            zid, kind = str(event.transport.zid), str(event.transport.whatami).lower()
            if event.kind == zenoh.SampleKind.PUT:
                connections.opened(zid, kind)
                log(f"router: {kind} {zid} connected{_where(info, event.transport.zid)} "
                    f"({describe(connections.counts())})")
            else:
                connections.closed(zid)
                log(f"router: {kind} {zid} left ({describe(connections.counts())})")

        listener = info.declare_transport_events_listener(on_transport, history=True)
        log(f"router: {cfg.zenoh.mode} {session.zid()} listening on {cfg.zenoh.listen or [ROUTER_ENDPOINT]}")
        last = t0
        while not stop:
            now = time.monotonic()
            if cfg.duration_s is not None and now - t0 >= cfg.duration_s:
                break
            if now - last >= cfg.status_every_s:
                last = now
                log(f"router: {describe(connections.counts())} connected")
            stop.wait(0.2)
        listener.undeclare()
    summary = {"seconds": round(time.monotonic() - t0, 2), "connected_at_exit": connections.counts(),
               "connections_seen": connections.seen, "peak_connected": connections.peak}
    write_json(cfg.summary, summary)
    return summary


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-router`: run, then print the exit summary as one JSON line."""
    return entry_point("plbm-router", RouterConfig, run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
