"""`plbm-netem`: a relay between operator and robot that drops, delays, duplicates and reorders StyleFrames by a
seeded loss model. Frames it cannot parse are relayed as they are (the robot validates); counts are printed on exit."""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack

from shared.errors import require_positive
from shared.loss import Delivery, LossModel, make_loss
from shared.process import StopFlag, check_writable, entry_point, say, write_json
from shared.wire import MAX_FRAME_BYTES, key_netem_style, key_operator_style
from shared.zenoh_config import (
    EPHEMERAL_LOOPBACK,
    ROBOT_ENDPOINT,
    ZenohArgs,
    build_config,
    open_session,
    watch_connections,
)


@dataclass
class NetemConfig:
    """The loss shim."""

    session: str = "default"  # Zenoh session name in the key expressions (the operator's and the robot's)
    loss_rate: float = 0.0  # Bernoulli loss probability (or the stationary loss rate with --burst-len)
    burst_len: float | None = None  # Gilbert-Elliott bursts with this mean length [frames]
    delay_ms: float = 0.0  # fixed delay
    jitter_ms: float = 0.0  # uniform jitter, +- this
    duplicate_rate: float = 0.0  # probability a frame is delivered twice
    reorder_rate: float = 0.0  # probability a frame is held back behind later ones
    seed: int = 0  # the decisions are a function of (seed, run, seq)
    duration_s: float | None = None  # stop after this long; None runs until SIGINT/SIGTERM
    summary: Path | None = None  # write the exit summary (the counts) here as JSON
    json: bool = False  # print the exit summary as JSON (the summary file is JSON either way)
    zenoh: ZenohArgs = field(default_factory=ZenohArgs)

    def __post_init__(self) -> None:
        require_positive("--duration-s", self.duration_s, "run until stopped")


def peek_run_seq(data: bytes) -> tuple[int, int] | None:
    """(run, seq) of a StyleFrame without validating the rest; None when the bytes do not say."""
    if len(data) > MAX_FRAME_BYTES:
        return None
    try:
        d = msgpack.unpackb(data, raw=False, max_bin_len=MAX_FRAME_BYTES, max_str_len=256, max_map_len=32,
                            max_array_len=64)
    except Exception:  # garbage of any kind: relay it unparsed
        return None
    if not isinstance(d, dict):
        return None
    run, seq = d.get("run"), d.get("seq")
    if isinstance(run, int) and isinstance(seq, int) and not isinstance(run | seq, bool) and run >= 0 and seq >= 0:
        return run, seq
    return None


@dataclass
class NetemCounts:
    """What the relay did."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    delayed: int = 0
    unparsed: int = 0

    def as_dict(self) -> dict[str, int]:
        """Counts by kind."""
        return dict(self.__dict__)


class Relay:
    """Applies the loss model to each payload and forwards the survivors (after their delay) via `send`."""

    def __init__(self, model: LossModel, send: Any, clock: Any = time.monotonic) -> None:
        self.model = model
        self.send = send
        self.clock = clock
        self.counts = NetemCounts()
        self._heap: list[tuple[float, int, bytes]] = []
        self._order = itertools.count()
        self._cv = threading.Condition()
        self._stop = False
        self._worker = threading.Thread(target=self._drain, daemon=True)
        self._worker.start()

    def on_bytes(self, data: bytes) -> Delivery:
        """Handle one payload from the operator."""
        self.counts.received += 1
        ids = peek_run_seq(data)
        if ids is None:
            self.counts.unparsed += 1
            decision = Delivery(False)
        else:
            decision = self.model.decide(*ids)
        if decision.drop:
            self.counts.dropped += 1
            return decision
        copies = 2 if decision.duplicate else 1
        self.counts.duplicated += copies - 1
        if decision.delay_ms <= 0:
            for _ in range(copies):
                self._forward(data)
            return decision
        self.counts.delayed += 1
        with self._cv:
            for _ in range(copies):
                heapq.heappush(self._heap, (self.clock() + decision.delay_ms / 1e3, next(self._order), data))
            self._cv.notify()
        return decision

    def _forward(self, data: bytes) -> None:
        self.send(data)
        self.counts.forwarded += 1

    def _drain(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (not self._heap or self._heap[0][0] > self.clock()):
                    timeout = None if not self._heap else max(self._heap[0][0] - self.clock(), 0.0)
                    self._cv.wait(timeout)
                if self._stop:
                    return
                _, _, data = heapq.heappop(self._heap)
            self._forward(data)

    def close(self) -> None:
        """Stop the delay worker (frames still held are dropped)."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._worker.join(timeout=1.0)


def run(cfg: NetemConfig, stop: StopFlag | None = None, log: Any = say) -> dict[str, Any]:
    """Relay until stopped; returns the counts."""
    import zenoh

    stop = stop if stop is not None else StopFlag()
    check_writable("--summary", cfg.summary)
    model = make_loss(cfg.loss_rate, cfg.burst_len, cfg.seed, cfg.delay_ms, cfg.jitter_ms, cfg.duplicate_rate,
                      cfg.reorder_rate)
    conf = build_config(cfg.zenoh, default_listen=[EPHEMERAL_LOOPBACK], default_connect=[ROBOT_ENDPOINT])
    t0 = time.monotonic()
    with open_session(conf) as session:
        links = watch_connections(session, "netem", log)
        pub = session.declare_publisher(key_netem_style(cfg.session), congestion_control=zenoh.CongestionControl.DROP,
                                        priority=zenoh.Priority.REAL_TIME, express=True)
        relay = Relay(model, pub.put)
        sub = session.declare_subscriber(key_operator_style(cfg.session),
                                         lambda s: relay.on_bytes(s.payload.to_bytes()))
        log(f"netem: {key_operator_style(cfg.session)} -> {key_netem_style(cfg.session)} with {model}")
        try:
            while not stop:
                if cfg.duration_s is not None and time.monotonic() - t0 >= cfg.duration_s:
                    break
                stop.wait(0.1)
        finally:
            sub.undeclare()
            relay.close()
            pub.undeclare()
            links.undeclare()
    summary = {"seconds": round(time.monotonic() - t0, 2), **relay.counts.as_dict(),
               "loss_rate_observed": round(relay.counts.dropped / max(relay.counts.received, 1), 4)}
    write_json(cfg.summary, summary)
    return summary


def human_summary(s: dict[str, Any]) -> str:
    """The exit summary in a line."""
    return (f"netem: {s['seconds']:.1f} s, forwarded {s['forwarded']} of {s['received']} frames (dropped "
            f"{s['dropped']}, observed loss {s['loss_rate_observed']:.3f})")


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-netem`: run, then print the exit summary (JSON with --json)."""
    return entry_point("plbm-netem", NetemConfig, run, __doc__, argv, human_summary)


if __name__ == "__main__":
    raise SystemExit(main())
