"""`plbm-lab soak`: demo traffic for a long time (30 min by default; a benchmark, not a test): the robot's resident
memory over time, its tick p99 and its counters at the end."""

from __future__ import annotations

import json
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from experiments.launch import free_port, launched
from experiments.transport import rss_mb


def run_soak(minutes: float = 30.0, loss_rate: float = 0.3, out: Path | None = None, sample_s: float = 10.0,
             log: Any = print) -> dict[str, Any]:
    """Robot, netem and operator for `minutes`; RSS sampled every `sample_s`."""
    out = out or Path("runs") / f"soak-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    seconds = minutes * 60
    samples: list[tuple[float, float]] = []
    with launched(out) as launcher:
        robot = launcher.start("robot", "robot_server.main", "--via-netem", "--zenoh.listen", endpoint, "--out",
                               str(out), "--rerun", "off", "--associator", str(out / "assoc.npz"),
                               "--summary", str(out / "summary.json"), "--status-every-s", "60")
        robot.wait_for("robot: listening", 60)
        netem = launcher.start("netem", "netem.main", "--loss-rate", str(loss_rate), "--zenoh.connect", endpoint)
        netem.wait_for("netem:", 30)
        op = launcher.start("operator", "operator_client.main", "--zenoh.connect", endpoint, "--no-keyboard",
                            "--decouple", ",".join(f"{t}-{t + 5}" for t in range(60, int(seconds), 120)),
                            "--duration-s", str(seconds), "--status-every-s", "60")
        op.wait_for("publishing", 60)
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds - 1 and op.popen.poll() is None:
            samples.append((time.monotonic() - t0, rss_mb(robot.popen.pid)))
            time.sleep(sample_s)
        op.popen.wait(60)
        netem.stop()
        robot.stop(120)
    s = json.loads((out / "summary.json").read_text())
    rss = np.asarray([r for _, r in samples])
    first_min = rss[: max(1, int(60 / sample_s))]
    result = {"minutes": minutes, "rss_mb_start": round(float(first_min.mean()), 1),
              "rss_mb_end": round(float(rss[-3:].mean()), 1), "rss_mb_max": round(float(rss.max()), 1),
              "rss_growth_mb": round(float(rss[-3:].mean() - first_min.mean()), 1),
              "tick_ms_p99": s["tick_ms"]["p99"], "timer_late_ms_p99": s["timer_late_ms"]["p99"],
              "received": s["received"], "rejected": s["rejected"], "ticks": s["ticks"],
              "collision_points": s["collision_points"], "associator": s["associator"],
              "rss_samples": [[round(t, 1), round(r, 1)] for t, r in samples]}
    (out / "soak.json").write_text(json.dumps(result, indent=2))
    return result
