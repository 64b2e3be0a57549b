"""The one place a `zenoh.Config` is built (DESIGN §2): loopback endpoints, peer mode, multicast scouting off; and the
account of who a session is connected to, for the processes' logs."""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from shared.errors import ConfigError

ROBOT_ENDPOINT = "tcp/127.0.0.1:7447"  # where plbm-robot listens by default
EPHEMERAL_LOOPBACK = "tcp/127.0.0.1:0"  # the others listen here, so gossip can mesh them on loopback only
ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"  # where plbm-router listens by default (the processes then run as clients)
# Zenoh's link protocols, and those whose address is host:port
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock")
HOST_PORT = ("tcp", "udp", "tls", "quic", "ws")


def check_endpoint(flag: str, endpoint: str) -> None:
    """A Zenoh endpoint, `<protocol>/<address>[?<metadata>][#<config>]`, checked before anything starts: Zenoh
    itself takes a bad port on --connect silently (it retries for ever) and a bad --listen only once the session
    opens."""
    proto, sep, rest = endpoint.partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if not sep or not address:
        raise ConfigError(f"{flag} {endpoint!r}: an endpoint is <protocol>/<address>, e.g. {ROBOT_ENDPOINT}")
    if proto not in PROTOCOLS:
        raise ConfigError(f"{flag} {endpoint!r}: unknown protocol {proto!r} (one of {', '.join(PROTOCOLS)})")
    if proto in HOST_PORT:
        host, colon, port = address.rpartition(":")
        if not colon or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ConfigError(f"{flag} {endpoint!r}: a {proto} address is host:port with a port 0-65535, "
                              f"e.g. {ROBOT_ENDPOINT}")


@dataclass
class ZenohArgs:
    """The Zenoh flags every process takes."""

    mode: Literal["peer", "client", "router"] = "peer"  # Zenoh session mode
    connect: list[str] = field(default_factory=list)  # endpoints to connect to, e.g. tcp/127.0.0.1:7447
    listen: list[str] = field(default_factory=list)  # endpoints to listen on
    zenoh_config: Path | None = None  # a JSON5 Zenoh config file (routers, TLS, user/password); flags override it

    def __post_init__(self) -> None:
        for flag, endpoints in (("--zenoh.connect", self.connect), ("--zenoh.listen", self.listen)):
            for endpoint in endpoints:
                check_endpoint(flag, endpoint)


def build_config(args: ZenohArgs, default_listen: list[str] | None = None, default_connect: list[str] | None = None):
    """A zenoh.Config from the flags; multicast scouting stays off unless the config file itself turns it on."""
    import zenoh

    if args.zenoh_config is not None:
        path = Path(args.zenoh_config)
        if not path.is_file():
            raise ConfigError(f"--zenoh.zenoh-config {path}: no such file")
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own error type for a bad file
            raise ConfigError(f"--zenoh.zenoh-config {path}: not a Zenoh config (JSON5): {_zenoh_said(exc)}") from exc
        text = path.read_text()
        explicit_multicast = "multicast" in text
    else:
        conf = zenoh.Config()
        explicit_multicast = False
    if not explicit_multicast:
        conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("mode", json.dumps(args.mode))
    listen = args.listen or (default_listen if args.zenoh_config is None else None)
    if args.mode == "client" and not args.listen:
        listen = None  # a client only connects: to a router
    connect = args.connect or (default_connect if args.zenoh_config is None else None)
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    return conf


class SessionError(OSError):
    """Zenoh could not open its session (a port in use, an unreachable router with a connect timeout, TLS files)."""


def _zenoh_said(exc: Exception) -> str:
    """Zenoh's error on one line, without its Rust source locations."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc)).replace("[", "").replace("]", "")
    return " ".join(text.split())


def open_session(conf):
    """`zenoh.open(conf)`, with Zenoh's error said in one line, without its Rust source locations."""
    import zenoh

    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        text = _zenoh_said(exc)
        hint = (" (another process listens there? give another --zenoh.listen)" if "in use" in text else
                " (is a router listening there? start plbm-router, or check --zenoh.connect)"
                if "Unable to connect" in text else "")
        raise SessionError(f"could not open the Zenoh session: {text}{hint}") from exc


KINDS = ("client", "peer", "router")  # Zenoh's kinds of node, as its `WhatAmI` prints them


class Connections:
    """The nodes a session is connected to, by Zenoh id, from its transport events (Zenoh's threads call `opened`
    and `closed`; a status line reads `counts`)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._open: dict[str, str] = {}  # zid -> kind
        self.seen = dict.fromkeys(KINDS, 0)  # connections opened since the start, by kind
        self.peak = dict.fromkeys(KINDS, 0)  # the most connected at once, by kind

    def opened(self, zid: str, kind: str) -> None:
        with self._lock:
            self._open[zid] = kind
            self.seen[kind] = self.seen.get(kind, 0) + 1
            self.peak[kind] = max(self.peak.get(kind, 0), self._counts().get(kind, 0))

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


def _remote_address(info: Any, zid: Any) -> str | None:
    """The address of the node `zid`'s link, as far as Zenoh tells."""
    try:
        return next((str(link.dst) for link in info.links() if link.zid == zid), None)
    except Exception:  # a detail of a log line: never worth the process
        return None


def watch_connections(session: Any, prog: str, log: Callable[[str], None],
                      connections: Connections | None = None, client_of_routers: bool = True) -> Any:
    """Log every node `session` connects to or loses (its kind, Zenoh id and address), the counts of `connections`
    (kept up to date when given) after each; returns the listener, to undeclare. A process that connects to routers
    (`client_of_routers`) connects again by itself once a lost one is back; its line says so, since its frames stop
    meanwhile."""
    import zenoh

    info = session.info

    def on_event(event: Any) -> None:
        zid, kind = str(event.transport.zid), str(event.transport.whatami).lower()
        if event.kind == zenoh.SampleKind.PUT:
            if connections is not None:
                connections.opened(zid, kind)
            where = _remote_address(info, event.transport.zid)
            line = f"{prog}: {kind} {zid} connected" + (f" from {where}" if where else "")
        else:
            if connections is not None:
                connections.closed(zid)
            line = f"{prog}: {kind} {zid} left" + (
                "; Zenoh connects again once it is back" if kind == "router" and client_of_routers else "")
        log(line + (f" ({describe(connections.counts())})" if connections is not None else ""))

    return info.declare_transport_events_listener(on_event, history=True)
