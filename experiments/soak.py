"""`plbm-lab soak`: demo traffic for a long time (30 min by default; a benchmark, not a test): each process's resident
memory over time and its growth rate once warm, the robot's tick p99, its counters and its safety figures at the end."""

from __future__ import annotations

import json
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from experiments.launch import free_port, launched
from experiments.transport import rss_mb

WARM_FRACTION = 0.5  # the growth rate is fitted over the run's second half: the first holds the start-up's
# allocations (the caches, the associator's first nodes), a leak shows as a rate that stays


def growth(samples: list[tuple[float, float]], warm_fraction: float = WARM_FRACTION) -> dict[str, float]:
    """A process's resident memory [MB] from its samples (time [s], RSS [MB]): at the start (the first minute's
    mean), at the end (the last three samples'), the most, and the rate over the warm part [MB/h] (a line fitted
    through the samples after `warm_fraction` of the run)."""
    t = np.asarray([s[0] for s in samples], dtype=float)
    r = np.asarray([s[1] for s in samples], dtype=float)
    start = float(r[t <= t[0] + 60.0].mean())
    warm = t >= t[0] + warm_fraction * (t[-1] - t[0])
    rate = float(np.polyfit(t[warm], r[warm], 1)[0]) * 3600.0 if warm.sum() >= 3 else float("nan")
    return {"start_mb": round(start, 1), "end_mb": round(float(r[-3:].mean()), 1), "max_mb": round(float(r.max()), 1),
            "growth_mb": round(float(r[-3:].mean()) - start, 1), "warm_rate_mb_per_h": round(rate, 2) + 0.0}


def run_soak(minutes: float = 30.0, loss_rate: float = 0.3, out: Path | None = None, sample_s: float = 10.0,
             log: Any = print) -> dict[str, Any]:
    """Robot, netem and operator for `minutes`; every process's RSS sampled every `sample_s`."""
    out = out or Path("runs") / f"soak-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    seconds = minutes * 60
    samples: dict[str, list[tuple[float, float]]] = {"robot": [], "netem": [], "operator": []}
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
        procs = {"robot": robot, "netem": netem, "operator": op}
        while time.monotonic() - t0 < seconds - 1 and op.popen.poll() is None:
            for name, proc in procs.items():
                samples[name].append((time.monotonic() - t0, rss_mb(proc.popen.pid)))
            time.sleep(sample_s)
        op.popen.wait(60)
        netem.stop()
        robot.stop(120)
    s = json.loads((out / "summary.json").read_text())
    robot_rss = growth(samples["robot"])
    result = {"minutes": minutes, "rss_mb_start": robot_rss["start_mb"], "rss_mb_end": robot_rss["end_mb"],
              "rss_mb_max": robot_rss["max_mb"], "rss_growth_mb": robot_rss["growth_mb"],
              "rss": {name: growth(v) for name, v in samples.items()},
              "tick_ms_p99": s["tick_ms"]["p99"], "timer_late_ms_p99": s["timer_late_ms"]["p99"],
              "age_at_use_ms": s["age_at_use_ms"], "received": s["received"], "rejected": s["rejected"],
              "ticks": s["ticks"], "replans": s["replans"], "collision_points": s["collision_points"],
              "crossings_pre_clamp": s["crossings_pre_clamp"],
              "executed_collision_points": s["executed_collision_points"],
              **{k: v for k, v in s.items() if k.startswith("contacts_")}, "last_line_cuts": s["guard_ticks"],
              "associator": s["associator"],
              "rss_samples": {name: [[round(t, 1), round(r, 1)] for t, r in v] for name, v in samples.items()}}
    (out / "soak.json").write_text(json.dumps(result, indent=2))
    return result
