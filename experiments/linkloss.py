"""`plbm-lab linkloss`: the operator and the robot on two network stacks joined by a virtual Ethernet pair whose
packets are dropped at random, to see what a lossy network does to the frames over Zenoh's TCP link (every frame
arrives, late, in bursts), beside what `plbm-netem` emulates (frames lost).

The operator runs in a network namespace of its own (`ip netns`), the robot in this one; nftables drops a share of
the pair's packets in both directions (`numgen random`: this also works on kernels without the netem qdisc). It
needs root, `ip` (iproute2) and `nft` (Debian's nftables); traffic stays on the pair's two addresses, inside this
machine. Everything it makes (the namespace, the pair, the nftables table) is removed afterwards, also on failure.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.launch import launched
from shared.errors import ConfigError

CLEAN_END_S = 1.0  # the operator's last second goes without loss (`run_condition`)


@dataclass(frozen=True)
class Pair:
    """The namespace, the two ends of the pair and their addresses."""

    netns: str
    host_if: str
    ns_if: str
    host_ip: str = "10.199.0.1"
    ns_ip: str = "10.199.0.2"
    prefix: int = 30
    table: str = "plbm_linkloss"

    @classmethod
    def for_process(cls, pid: int | None = None) -> Pair:
        """Names of this process's own (a concurrent run has others)."""
        tag = f"{(pid or os.getpid()) % 100000:05d}"
        return cls(netns=f"plbm-loss-{tag}", host_if=f"plbm{tag}a", ns_if=f"plbm{tag}b")


def loss_rules(pair: Pair, percent: int) -> list[list[str]]:
    """The nft commands that drop `percent` % of the pair's packets each way (none at 0)."""
    table = ["inet", pair.table]
    rules = [["add", "table", *table]]
    if percent <= 0:
        return rules
    for chain, hook, side in (("out", "output", "oifname"), ("in", "input", "iifname")):
        rules += [["add", "chain", *table, chain, "{", "type", "filter", "hook", hook, "priority", "0", ";", "policy",
                   "accept", ";", "}"],
                  ["add", "rule", *table, chain, side, pair.host_if, "numgen", "random", "mod", "100", "lt",
                   str(percent), "drop"]]
    return rules


def missing_tools() -> str | None:
    """Why this machine cannot run it, or None."""
    if sys.platform != "linux":
        return "it needs Linux's network namespaces"
    if os.geteuid() != 0:
        return "it needs root (network namespaces and nftables)"
    for tool, package in (("ip", "iproute2"), ("nft", "nftables")):
        if shutil.which(tool) is None:
            return f"it needs `{tool}` (Debian's {package} package)"
    return None


def _run(*argv: str) -> None:
    done = subprocess.run(argv, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise ConfigError(f"{' '.join(argv)}: {done.stderr.strip() or f'exit {done.returncode}'}")


@contextmanager
def lossy_pair(pair: Pair) -> Iterator[Pair]:
    """The namespace and the pair, up; removed on the way out, whatever happened."""
    try:
        _run("ip", "netns", "add", pair.netns)
        _run("ip", "link", "add", pair.host_if, "type", "veth", "peer", "name", pair.ns_if)
        _run("ip", "link", "set", pair.ns_if, "netns", pair.netns)
        _run("ip", "addr", "add", f"{pair.host_ip}/{pair.prefix}", "dev", pair.host_if)
        _run("ip", "link", "set", pair.host_if, "up")
        for argv in (("ip", "addr", "add", f"{pair.ns_ip}/{pair.prefix}", "dev", pair.ns_if),
                     ("ip", "link", "set", pair.ns_if, "up"), ("ip", "link", "set", "lo", "up")):
            _run("ip", "netns", "exec", pair.netns, *argv)
        yield pair
    finally:
        set_loss(pair, None)
        subprocess.run(["ip", "link", "del", pair.host_if], capture_output=True, check=False)
        subprocess.run(["ip", "netns", "del", pair.netns], capture_output=True, check=False)


def set_loss(pair: Pair, percent: int | None) -> None:
    """Drop `percent` % of the pair's packets each way from now on (None: the table removed)."""
    subprocess.run(["nft", "delete", "table", "inet", pair.table], capture_output=True, check=False)
    if percent is not None:
        for rule in loss_rules(pair, percent):
            _run("nft", *rule)


def run_condition(pair: Pair, percent: int, seconds: float, out: Path, port: int) -> dict[str, Any]:
    """The robot here, the operator in the namespace, `percent` % of the packets lost each way once both are up."""
    endpoint = f"tcp/{pair.host_ip}:{port}"
    set_loss(pair, None)
    with launched(out) as launcher:
        robot = launcher.start("robot", "robot_server.main", "--zenoh.listen", endpoint, "--out", str(out),
                               "--rerun", "off", "--associator", str(out / "assoc.npz"),
                               "--summary", str(out / "robot.json"))
        robot.wait_for("robot: listening", 60)
        operator = launcher.start(
            "operator", "experiments.linkloss", "--netns", pair.netns, "--", "-m", "operator_client.main",
            "--zenoh.connect", endpoint, "--no-keyboard", "--duration-s", str(seconds), "--summary",
            str(out / "operator.json"))
        operator.wait_for("publishing", 60)
        set_loss(pair, percent)
        # the loss ends a second before the operator does: frames still held up by a retransmission when it exits
        # go with its session (the last 11 of 180 in one run of ten), a loss of the experiment's end, not of TCP's
        time.sleep(max(seconds - CLEAN_END_S, 0.0))
        set_loss(pair, None)
        operator.popen.wait(seconds + 60)
        robot.stop(60)
    r = json.loads((out / "robot.json").read_text())
    o = json.loads((out / "operator.json").read_text())
    return {"loss_pct": percent, "frames_sent": o["frames_sent"], "frames_accepted": r["accepted"],
            "latency_ms": r["latency_ms"], "age_at_use_ms": r["age_at_use_ms"], "overwritten": r["overwritten"],
            "ticks": r["ticks"], "executed_collision_points": r["executed_collision_points"]}


def run_linkloss(losses: tuple[int, ...], seconds: float, out: Path) -> dict[str, Any]:
    """Every loss in turn, through one pair made for the run."""
    why = missing_tools()
    if why is not None:
        raise ConfigError(f"linkloss: {why}")
    from experiments.launch import free_port

    results = []
    with lossy_pair(Pair.for_process()) as pair:
        for percent in losses:
            folder = out / f"loss{percent}"
            folder.mkdir(parents=True, exist_ok=True)
            results.append(run_condition(pair, percent, seconds, folder, free_port()))
    return {"seconds": seconds, "link": "tcp", "results": results, "out": str(out)}


def _exec_in_netns(argv: list[str]) -> int:
    """`python -m experiments.linkloss --netns NAME -- ARGS...`: run `python ARGS...` in that namespace (the
    launcher starts modules; this is the module that puts the operator on the other side of the pair)."""
    name, rest = argv[1], argv[3:]
    os.execvp("ip", ["ip", "netns", "exec", name, sys.executable, *rest])
    return 1  # not reached


if __name__ == "__main__":
    if len(sys.argv) > 3 and sys.argv[1] == "--netns" and sys.argv[3] == "--":
        raise SystemExit(_exec_in_netns(sys.argv[1:]))
    raise SystemExit("usage: python -m experiments.linkloss --netns NAME -- ARGS...")
