"""`plbm-router`: a Zenoh router (the Python package in router mode) that a site's sessions connect to as clients.

Configured like the other processes: `--zenoh.listen`, `--zenoh.connect` (another router: a mesh of sites),
`--zenoh.zenoh-config FILE` for TLS and user/password. Multicast scouting stays off. It routes by key expression,
so each session's keys (`plbm/<session>/...`) reach only that session's processes. It says who connects and leaves
(the kind of node, its Zenoh id, where from), and how many of each kind are connected, in its status line.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.errors import ConfigError, require_positive
from shared.process import StopFlag, check_writable, entry_point, say, write_json
from shared.zenoh_config import (
    ROUTER_ENDPOINT,
    Connections,
    ZenohArgs,
    build_config,
    describe,
    open_session,
    watch_connections,
)


@dataclass
class RouterConfig:
    """The router."""

    zenoh: ZenohArgs = field(default_factory=lambda: ZenohArgs(mode="router"))
    duration_s: float | None = None  # stop after this long; None runs until SIGINT/SIGTERM
    status_every_s: float = 30.0  # one status line this often
    summary: Path | None = None  # write the exit summary here as JSON

    def __post_init__(self) -> None:
        require_positive("--status-every-s", self.status_every_s)
        require_positive("--duration-s", self.duration_s, "run until stopped")
        if self.zenoh.mode == "client":
            raise ConfigError("--zenoh.mode client: plbm-router is the router the clients connect to; run it as "
                              "a router (the default) or a peer")


def run(cfg: RouterConfig, stop: StopFlag | None = None, log: Any = say) -> dict[str, Any]:
    """Route until stopped, saying who connects and leaves; returns how long it ran and who connected."""
    stop = stop if stop is not None else StopFlag()
    check_writable("--summary", cfg.summary)
    conf = build_config(cfg.zenoh, default_listen=[ROUTER_ENDPOINT], default_connect=[])
    connections = Connections()
    t0 = time.monotonic()
    with open_session(conf) as session:
        log(f"router: {cfg.zenoh.mode} {session.zid()} listening on {cfg.zenoh.listen or [ROUTER_ENDPOINT]}")
        listener = watch_connections(session, "router", log, connections, client_of_routers=False)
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
