"""`plbm-router`: a Zenoh router (the Python package in router mode) that a site's sessions connect to as clients.

Configured like the other processes: `--zenoh.listen`, `--zenoh.connect` (another router: a mesh of sites),
`--zenoh.zenoh-config FILE` for TLS and user/password. Multicast scouting stays off. It routes by key expression,
so each session's keys (`plbm/<session>/...`) reach only that session's processes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.process import StopFlag, entry_point, write_json
from shared.zenoh_config import ROUTER_ENDPOINT, ZenohArgs, build_config, open_session


@dataclass
class RouterConfig:
    """The router."""

    zenoh: ZenohArgs = field(default_factory=lambda: ZenohArgs(mode="router"))
    duration_s: float | None = None  # stop after this long; None runs until SIGINT/SIGTERM
    status_every_s: float = 30.0  # one status line this often
    summary: Path | None = None  # write the exit summary here as JSON


def run(cfg: RouterConfig, stop: StopFlag | None = None, log: Any = print) -> dict[str, Any]:
    """Route until stopped; returns how long it ran."""
    stop = stop if stop is not None else StopFlag()
    conf = build_config(cfg.zenoh, default_listen=[ROUTER_ENDPOINT], default_connect=[])
    t0 = time.monotonic()
    with open_session(conf) as session:
        log(f"router: {cfg.zenoh.mode} {session.zid()} listening on {cfg.zenoh.listen or [ROUTER_ENDPOINT]}")
        last = t0
        while not stop:
            now = time.monotonic()
            if cfg.duration_s is not None and now - t0 >= cfg.duration_s:
                break
            if now - last >= cfg.status_every_s:
                last = now
                info = session.info
                log(f"router: {len(list(info.peers_zid()))} peers, {len(list(info.routers_zid()))} routers")
            stop.wait(0.2)
    summary = {"seconds": round(time.monotonic() - t0, 2)}
    write_json(cfg.summary, summary)
    return summary


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-router`: run, then print the exit summary as one JSON line."""
    return entry_point("plbm-router", RouterConfig, run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
