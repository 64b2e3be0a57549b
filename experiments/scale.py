"""Many sessions through one Zenoh router: N operator-robot pairs (and a netem each, optionally) on this machine,
as a site would run them; transport latency, tick lateness, frames, cross-session leaks and CPU per session."""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.launch import Proc, free_port, launched
from shared.errors import PlbmError

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far [s] (Linux)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def run_queue_wait_s(pid: int) -> float:
    """Time the process's threads have spent runnable but waiting for a core so far [s] (Linux schedstat)."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[1])
        except (OSError, IndexError, ValueError):
            continue  # a thread that ended in between
    return total / 1e9


def run_sessions(n: int, seconds: float, netem: bool, out: Path, loss_rate: float = 0.3, probes: bool = False
                 ) -> dict[str, Any]:
    """One condition: a router and n sessions for `seconds` of operator frames; with `probes`, a passive listener of
    every session's frames and an idle probe publisher on the same router (experiments/netprobe.py), whose ages
    tell the link's share of the robots' transport latency."""
    router_ep = f"tcp/127.0.0.1:{free_port()}"
    client = ("--zenoh.mode", "client", "--zenoh.connect", router_ep)
    with launched(out) as launcher:
        router = launcher.start("router", "router.main", "--zenoh.listen", router_ep)
        router.wait_for("router:", 30)
        watchers: list[Proc] = []
        if probes:
            watchers.append(launcher.start("netlisten", "experiments.netprobe", "listen", "--connect", router_ep,
                                           "--summary", str(out / "netlisten.json")))
            watchers[0].wait_for("netprobe: listening", 60)
        robots: list[Proc] = []
        for k in range(n):
            robots.append(launcher.start(
                f"robot{k}", "robot_server.main", "--session", f"s{k}", *client, "--out", str(out / f"robot{k}"),
                "--rerun", "off", "--associator", str(out / f"assoc{k}.npz"), "--log-seqs",
                "--summary", str(out / f"robot{k}.json"), *(("--via-netem",) if netem else ())))
        for r in robots:
            r.wait_for("robot: listening", 120)
        relays = []
        if netem:
            for k in range(n):
                relays.append(launcher.start(f"netem{k}", "netem.main", "--session", f"s{k}", *client,
                                             "--loss-rate", str(loss_rate), "--seed", str(k)))
            for r in relays:
                r.wait_for("netem:", 60)
        if probes:
            watchers.append(launcher.start("netprobe", "experiments.netprobe", "publish", "--connect", router_ep))
            watchers[1].wait_for("netprobe: publishing", 60)
        time.sleep(1.0)  # routes to the new subscribers
        operators = [launcher.start(f"operator{k}", "operator_client.main", "--session", f"s{k}", *client,
                                    "--no-keyboard", "--duration-s", str(seconds), "--seed", str(k),
                                    "--summary", str(out / f"operator{k}.json")) for k in range(n)]
        everyone = [router, *robots, *operators, *relays, *watchers]
        time.sleep(1.0)  # past the operators' start-up (model loading)
        cpu0 = {p.name: cpu_seconds(p.popen.pid) for p in everyone}
        wait0 = {p.name: run_queue_wait_s(p.popen.pid) for p in everyone}
        t0 = time.monotonic()
        time.sleep(max(seconds - 3.0, 1.0))  # steady state, before the operators exit
        cpu = {p.name: cpu_seconds(p.popen.pid) - cpu0[p.name] for p in everyone}
        waited = {p.name: run_queue_wait_s(p.popen.pid) - wait0[p.name] for p in everyone}
        wall = time.monotonic() - t0
        for op in operators:
            op.popen.wait(seconds + 120)
        time.sleep(0.5)
        exits = {p.name: p.stop(60) for p in [*reversed(watchers), *relays, *robots]}
        router.stop(30)
    for k in range(n):  # a process that died or hung says how, instead of a missing file
        if not (out / f"robot{k}.json").is_file():
            tail = "\n".join(robots[k].text().splitlines()[-30:])
            raise PlbmError(f"robot{k} wrote no summary (exit code {exits[f'robot{k}']}); its log ends:\n{tail}")
        if not (out / f"operator{k}.json").is_file():
            raise PlbmError(f"operator{k} wrote no summary (exit code {operators[k].popen.returncode})")
    ops = [json.loads((out / f"operator{k}.json").read_text()) for k in range(n)]
    robo = [json.loads((out / f"robot{k}.json").read_text()) for k in range(n)]
    wrong = 0
    for op, rb in zip(ops, robo, strict=True):
        foreign = sum(1 for run, _ in rb.get("accepted_seqs", []) if run != op["run"])
        wrong += foreign + rb["rejected"].get("wrong_session", 0)
    transport = [rb["stages_ms"]["transport"] for rb in robo]
    pooled = np.concatenate([np.asarray(rb["transport_ms_each"], dtype=float) for rb in robo])
    probed: dict[str, Any] = {}
    if probes:
        if not (out / "netlisten.json").is_file():
            raise PlbmError(f"the listener wrote no summary (exit code {exits['netlisten']})")
        heard = json.loads((out / "netlisten.json").read_text())
        frames, probe = heard.get("frames") or {}, heard.get("probe") or {}
        probed = {"listener_frames": frames.get("n", 0), "listener_ms_p50": frames.get("p50"),
                  "listener_ms_p99": frames.get("p99"), "probe_messages": probe.get("n", 0),
                  "probe_ms_p50": probe.get("p50"), "probe_ms_p99": probe.get("p99")}
    per_session_cpu = [cpu.get(f"robot{k}", 0.0) + cpu.get(f"netem{k}", 0.0) for k in range(n)]
    return {
        "sessions": n,
        # over every frame of every session: the latency a frame sees at this many sessions (the target's figure)
        "transport_ms_p50": round(float(np.percentile(pooled, 50)), 3) if len(pooled) else None,
        "transport_ms_p99": round(float(np.percentile(pooled, 99)), 3) if len(pooled) else None,
        # the slowest session's own p99 (600 frames in 20 s): the worst-off operator's, and of n noisy estimates
        # the largest, so it tends to lie above the pooled p99 even when every session's latency is alike
        "transport_ms_p99_worst_session": round(float(max(t["p99"] for t in transport)), 3),
        "tick_late_ms_p99": round(float(max(rb["timer_late_ms"]["p99"] for rb in robo)), 3),
        # the sender's share of the transport: an operator's msgpack encoding and its Zenoh put call, the slowest
        "operator_put_ms_p99": round(float(max(op["publish_us_p99"] for op in ops)) / 1e3, 3),
        # what an operator feels: a frame's capture to its use by the robot's tick (transport, then the tick's wait)
        "age_at_use_ms_p50": round(float(np.median([rb["age_at_use_ms"]["p50"] for rb in robo])), 3),
        "age_at_use_ms_p99": round(float(max(rb["age_at_use_ms"]["p99"] for rb in robo)), 3),
        "frames_sent": int(sum(op["frames_sent"] for op in ops)),
        "frames_received": int(sum(rb["received"] for rb in robo)),
        "frames_accepted": int(sum(rb["accepted"] for rb in robo)),
        "frames_rejected": int(sum(sum(rb["rejected"].values()) for rb in robo)),
        "frames_wrong_session": wrong,
        "robot_cpu_pct_per_session": round(100 * float(np.mean(per_session_cpu)) / wall, 1),  # with its netem
        "operator_cpu_pct_per_session": round(100 * float(np.mean([cpu[f"operator{k}"] for k in range(n)])) / wall,
                                              1),
        "router_cpu_pct": round(100 * cpu["router"] / wall, 1),
        "machine_cpu_pct": round(100 * sum(cpu.values()) / wall / (os.cpu_count() or 1), 1),  # of all its cores
        # how long a process's threads waited, runnable, for a core (per second): the queueing behind the p99
        "run_queue_wait_ms_per_s": round(1000 * float(np.mean(list(waited.values()))) / wall, 2),
        **probed,
    }


def judge(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The target over the conditions (sorted by their session count): each one's transport p99 (over all its
    frames) over a single session's, written into its row as `p99_over_one` (and the slowest session's p99 over it as
    `worst_p99_over_one`), the most sessions' ratio, whether it is at most 2x, and how many sessions this machine
    carried within that bound (the largest count up to which every condition's p99 stayed within 2x). Without a
    single-session condition there is nothing to compare with: the ratios and the check are None; a condition that
    received no frame has no p99 and fails."""
    one = next((r for r in rows if r["sessions"] == 1), None)
    base = None if one is None or one["transport_ms_p99"] is None else max(one["transport_ms_p99"], 1e-9)

    def over(ms: float | None) -> float | None:
        return None if base is None or ms is None else round(ms / base, 3)

    for r in rows:
        r["p99_over_one"] = over(r["transport_ms_p99"])
        r["worst_p99_over_one"] = over(r["transport_ms_p99_worst_session"])
    carried: int | None = None
    if base is not None:
        for r in rows:
            if r["p99_over_one"] is None or r["p99_over_one"] > 2.0:
                break
            carried = r["sessions"]
    ratio = rows[-1]["p99_over_one"]
    return {"p99_ratio_most_over_one": ratio, "worst_session_p99_ratio_most_over_one": rows[-1]["worst_p99_over_one"],
            "sessions_within_2x": carried,
            "checks": {"p99_at_most_2x": None if base is None else ratio is not None and ratio <= 2.0,
                       "no_frame_crossed_sessions": all(r["frames_wrong_session"] == 0 for r in rows)}}


def run_scale(sessions: tuple[int, ...] = (1, 2, 4, 8), seconds: float = 20.0, netem: bool = False,
              out: Path | None = None, probes: bool = False) -> dict[str, Any]:
    """Every condition, fewest sessions first, and the target: transport p99 at the most sessions at most 2x a
    single session's (`judge`)."""
    out = out or Path(tempfile.mkdtemp(prefix="plbm-scale-"))
    rows = [run_sessions(n, seconds, netem, out / f"n{n}", probes=probes) for n in sorted(set(sessions))]
    return {"results": rows, "netem": netem, "probes": probes, "seconds_per_condition": seconds, **judge(rows),
            "out": str(out)}
