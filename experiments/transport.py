"""Transport figures: raw Zenoh ping-pong between two processes, and operator -> robot through the real processes."""

from __future__ import annotations

import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.launch import free_port, launched
from shared.errors import PlbmError
from shared.zenoh_config import EPHEMERAL_LOOPBACK, ZenohArgs, build_config

ECHO = """
import sys, time, zenoh
sys.path.insert(0, {root!r})
from shared.process import tune_process
from shared.zenoh_config import ZenohArgs, build_config
tune_process()  # as every process of the project runs
conf = build_config(ZenohArgs(), default_listen=[{endpoint!r}], default_connect=[])
with zenoh.open(conf) as s:
    pub = s.declare_publisher("bench/pong", congestion_control=zenoh.CongestionControl.DROP, express=True)
    sub = s.declare_subscriber("bench/ping", lambda x: pub.put(x.payload))
    print("echo ready", flush=True)
    time.sleep(120)
"""

ONEWAY = """
import sys, time, zenoh
sys.path.insert(0, {root!r})
from shared.process import tune_process
from shared.zenoh_config import ZenohArgs, build_config
tune_process()  # as every process of the project runs
conf = build_config(ZenohArgs(), default_listen=[{endpoint!r}], default_connect=[])
got = []
def on_frame(sample):
    recv_ns = time.time_ns()
    got.append(recv_ns - int.from_bytes(sample.payload.to_bytes()[:8], "little"))
with zenoh.open(conf) as s:
    sub = s.declare_subscriber("bench/oneway", on_frame)
    print("oneway ready", flush=True)
    while sys.stdin.readline().strip() != "done":
        pass
    print("oneway " + " ".join(str(x) for x in got), flush=True)
"""


def zenoh_oneway(n: int = 400, payload_bytes: int = 600, interval_s: float = 1.0 / 30.0) -> np.ndarray:
    """One-way latency [ms] of raw Zenoh, as the link is measured: a wall-clock stamp just before `put`, read in
    the other process's callback; `n` frames `interval_s` apart from a sender that sleeps in between.

    Unlike a ping-pong's half round trip, which averages a cold put (after a sleep) with the echo's warm one, this
    is what one frame of the operator pays in Zenoh alone.
    """
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with launched(Path(tempfile.mkdtemp(prefix="plbm-oneway-"))) as launcher:
        receiver = _start_peer(launcher, "oneway", ONEWAY, endpoint, stdin=True)
        popen = receiver.popen
        conf = build_config(ZenohArgs(), default_listen=[EPHEMERAL_LOOPBACK], default_connect=[endpoint])
        with zenoh.open(conf) as s:
            pub = s.declare_publisher("bench/oneway", congestion_control=zenoh.CongestionControl.DROP,
                                      priority=zenoh.Priority.REAL_TIME, express=True)
            _wait_matched(pub)
            pad = b"x" * max(payload_bytes - 8, 0)
            for _ in range(n):
                pub.put(time.time_ns().to_bytes(8, "little") + pad)
                time.sleep(interval_s)
            time.sleep(0.2)
            pub.undeclare()
        assert popen.stdin is not None
        popen.stdin.write(b"done\n")
        popen.stdin.flush()
        popen.wait(10)
    lines = [x for x in receiver.text().splitlines() if x.startswith("oneway ") and x != "oneway ready"]
    if not lines:
        raise PlbmError(f"the one-way receiver reported nothing:\n{receiver.text()}")
    return np.asarray([int(x) for x in lines[0].split()[1:]], dtype=float) / 1e6


def zenoh_ping(n: int = 2000, payload_bytes: int = 200, interval_s: float = 0.002, spin: bool = True) -> np.ndarray:
    """One-way latency [ms] = round trip / 2, to an echo in another process, `n` pings `interval_s` apart.

    `spin`: wait for the pong in a busy loop (the lowest latency); otherwise block on an event, as a process that
    sleeps between frames does.
    """
    import zenoh

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with launched(Path(tempfile.mkdtemp(prefix="plbm-ping-"))) as launcher:
        _start_peer(launcher, "echo", ECHO, endpoint)
        conf = build_config(ZenohArgs(), default_listen=[EPHEMERAL_LOOPBACK], default_connect=[endpoint])
        with zenoh.open(conf) as s:
            got: list[int] = []
            arrived = threading.Event()

            def on_pong(_: object) -> None:
                got.append(time.perf_counter_ns())
                arrived.set()

            sub = s.declare_subscriber("bench/pong", on_pong)
            pub = s.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.DROP, express=True)
            _wait_matched(pub)
            rtt = []
            data = b"x" * payload_bytes
            for _ in range(n):
                before = len(got)
                arrived.clear()
                t0 = time.perf_counter_ns()
                pub.put(data)
                if spin:
                    while len(got) == before and time.perf_counter_ns() - t0 < 50_000_000:
                        time.sleep(0)
                else:
                    arrived.wait(0.05)
                if len(got) > before:
                    rtt.append((got[-1] - t0) / 1e6)
                time.sleep(interval_s)
            sub.undeclare()
            pub.undeclare()
    return np.asarray(rtt) / 2.0


def _wait_matched(pub: Any) -> None:
    """Wait until a publisher's subscriber is there (10 s at most), then half a second for the route to settle."""
    deadline = time.monotonic() + 10
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)


def _start_peer(launcher, name: str, template: str, endpoint: str, stdin: bool = False):
    """Write one of the scripts above as `<name>.py`, run it as a launched process listening on `endpoint` (its
    stdin a pipe with `stdin`), and return it once it prints `<name> ready`."""
    import subprocess

    from experiments.launch import Proc

    script = Path(launcher.out) / f"{name}.py"
    script.write_text(template.format(root=str(Path(__file__).resolve().parents[1]), endpoint=endpoint))
    log = launcher.out / f"{name}.log"
    with log.open("wb") as f:
        popen = subprocess.Popen([sys.executable, str(script)], stdout=f, stderr=subprocess.STDOUT,
                                 stdin=subprocess.PIPE if stdin else subprocess.DEVNULL)
    proc = Proc(name, popen, log)
    launcher.procs.append(proc)
    proc.wait_for(f"{name} ready", 30)
    return proc


def rss_mb(pid: int) -> float:
    """Resident memory of a process [MB] (Linux)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024.0
    return float("nan")


def measure_transport(seconds: float = 60.0) -> dict[str, float]:
    """Run robot and operator for `seconds`; transport latency, age at use, timer lateness, robot RSS.

    The baseline is raw Zenoh at the operator's rate (a ping every 33 ms, the pinger sleeping in between, as the
    processes do), half of it measured before the session and half after; back-to-back pings every 2 ms with a
    spinning pinger are faster (caches and cores stay warm) and are reported beside it.
    """
    before = zenoh_ping(n=300, interval_s=1.0 / 30.0, spin=False)  # half before the session, half after it: a
    # virtual machine's speed drifts by tens of percent within minutes, and the baseline brackets the link
    fast = zenoh_ping()
    oneway = zenoh_oneway()
    out = Path(tempfile.mkdtemp(prefix="plbm-transport-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with launched(out) as launcher:
        robot = launcher.start_robot(endpoint)
        op = launcher.start("operator", "operator_client.main", "--zenoh.connect", endpoint, "--no-keyboard",
                            "--duration-s", str(seconds), "--summary", str(out / "operator.json"))
        op.wait_for("publishing", 60)
        time.sleep(seconds - 1.0)
        rss = rss_mb(robot.popen.pid)
        op.popen.wait(30)
        robot.stop(60)
    after = zenoh_ping(n=300, interval_s=1.0 / 30.0, spin=False)
    ping = np.concatenate([before, after])
    s = json.loads((out / "summary.json").read_text())
    operator = json.loads((out / "operator.json").read_text())
    p50 = float(np.percentile(ping, 50))
    stages = s["stages_ms"]
    transport = stages["transport"]  # the operator's publish stamp -> the robot's callback
    return {
        "zenoh_ping_ms_p50": round(p50, 3), "zenoh_ping_ms_p99": round(float(np.percentile(ping, 99)), 3),
        "transport_ms_p50": transport["p50"], "transport_ms_p99": transport["p99"],
        "transport_over_ping_p50": round(transport["p50"] / max(p50, 1e-9), 3),
        "zenoh_ping_ms_p50_before": round(float(np.percentile(before, 50)), 3),
        "zenoh_ping_ms_p50_after": round(float(np.percentile(after, 50)), 3),
        "zenoh_ping_2ms_ms_p50": round(float(np.percentile(fast, 50)), 3),
        "zenoh_ping_2ms_ms_p99": round(float(np.percentile(fast, 99)), 3),
        "transport_over_ping_2ms_p50": round(transport["p50"] / max(float(np.percentile(fast, 50)), 1e-9), 3),
        "zenoh_oneway_ms_p50": round(float(np.percentile(oneway, 50)), 3),
        "zenoh_oneway_ms_p99": round(float(np.percentile(oneway, 99)), 3),
        "transport_over_oneway_p50": round(transport["p50"] / max(float(np.percentile(oneway, 50)), 1e-9), 3),
        **{f"stage_{k}_ms_{q}": v[q] for k, v in stages.items() for q in ("p50", "p99")},
        "stage_publish_call_us_p50": operator["publish_us_p50"],
        "stage_publish_call_us_p99": operator["publish_us_p99"],
        "capture_to_receive_ms_p50": s["latency_ms"]["p50"], "capture_to_receive_ms_p99": s["latency_ms"]["p99"],
        "age_at_use_ms_p50": s["age_at_use_ms"]["p50"], "age_at_use_ms_p99": s["age_at_use_ms"]["p99"],
        "timer_jitter_ms_p99": s["timer_late_ms"]["p99"], "robot_rss_mb": round(rss, 1),
        "robot_tick_ms_p99_live": s["tick_ms"]["p99"],
    }
