"""Two light processes that tell the network's share of a latency from a robot's (`plbm-lab scale --probes`).

`listen` subscribes, through the same router as the sessions, to every session's style frames and to the probe's,
and records each one's age at its callback (the operator's publish stamp to here); it does nothing else, so its
figure is the link's alone. `publish` is an idle process that puts a stamped message on its own session's key at
30 Hz: its messages' age at the listener is the router path's with no operator behind it.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

from shared.metrics import percentiles
from shared.process import RateTimer, StopFlag, cli_main, write_json
from shared.zenoh_config import ZenohArgs, build_config

PROBE_SESSION = "probe"  # the probe's own session name: no robot listens to it
STYLE_KEYS = "plbm/*/operator/style"  # every session's frames, and the probe's


def probe_key() -> str:
    """The key the probe publishes on."""
    return STYLE_KEYS.replace("*", PROBE_SESSION)


def publish_stamp_of(payload: bytes) -> int | None:
    """The publish stamp [ns] of a style frame or a probe message, or None when it has none."""
    import msgpack

    try:
        d = msgpack.unpackb(payload)
    except Exception:  # a payload we do not know: not ours to judge here
        return None
    stamps = d.get("stamps") if isinstance(d, dict) else None
    stamp = stamps.get("publish") if isinstance(stamps, dict) else None
    return int(stamp) if isinstance(stamp, int) else None


def summarize(ages_ms: dict[str, list[float]]) -> dict[str, Any]:
    """Per key and in all: how many, and the p50 / p99 / max of their ages [ms]."""
    def stats(v: list[float]) -> dict[str, float]:
        return {"n": len(v), **percentiles(v)}

    probe = ages_ms.get(probe_key(), [])
    frames = [a for key, v in ages_ms.items() if key != probe_key() for a in v]
    return {"keys": {k: stats(v) for k, v in sorted(ages_ms.items()) if v},
            "frames": stats(frames) if frames else None, "probe": stats(probe) if probe else None}


def listen(zenoh_args: ZenohArgs, summary: Path, stop: StopFlag) -> dict[str, Any]:
    """Record every style frame's and probe message's age at this callback until stopped; write the summary."""
    import zenoh

    ages: dict[str, list[float]] = {}
    lock = threading.Lock()

    def on_sample(sample: Any) -> None:
        now = time.time_ns()
        stamp = publish_stamp_of(sample.payload.to_bytes())
        if stamp is not None:
            with lock:
                ages.setdefault(str(sample.key_expr), []).append((now - stamp) / 1e6)

    with zenoh.open(build_config(zenoh_args)) as session:
        sub = session.declare_subscriber(STYLE_KEYS, on_sample)
        print("netprobe: listening", flush=True)
        while not stop.wait(0.2):
            pass
        sub.undeclare()
    with lock:
        result = summarize(ages)
    write_json(summary, result)
    return result


def publish(zenoh_args: ZenohArgs, rate_hz: float, stop: StopFlag) -> int:
    """Put a stamped message on the probe's key at `rate_hz` until stopped; how many were put."""
    import msgpack
    import zenoh

    sent = 0
    with zenoh.open(build_config(zenoh_args)) as session:
        pub = session.declare_publisher(probe_key())
        print("netprobe: publishing", flush=True)
        timer = RateTimer(rate_hz)
        while not stop:
            timer.wait(stop)
            pub.put(msgpack.packb({"stamps": {"publish": time.time_ns()}}))
            sent += 1
        pub.undeclare()
    return sent


def main(argv: list[str] | None = None) -> int:
    """`python -m experiments.netprobe listen|publish --connect ENDPOINT [--summary FILE]` (client of a router)."""
    parser = argparse.ArgumentParser(prog="netprobe", description=__doc__)
    parser.add_argument("role", choices=("listen", "publish"))
    parser.add_argument("--connect", required=True, help="the router's endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--summary", type=Path, help="listen: write the ages here as JSON")
    parser.add_argument("--rate-hz", type=float, default=30.0, help="publish: messages a second")
    args = parser.parse_args(argv)
    zenoh_args = ZenohArgs(mode="client", connect=[args.connect])

    def body() -> None:
        stop = StopFlag()
        if args.role == "listen":
            print(json.dumps(listen(zenoh_args, args.summary, stop)))
        else:
            print(json.dumps({"sent": publish(zenoh_args, args.rate_hz, stop)}))

    return cli_main("netprobe", body)


if __name__ == "__main__":
    sys.exit(main())
