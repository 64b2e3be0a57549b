"""The three real processes on loopback: loss, the watchdog, restarts and hostile frames (issue 5)."""

from __future__ import annotations

import json
import os
import signal
import time

import msgpack
import numpy as np
import pytest

from shared.wire import StyleFrame, key_operator_style, key_robot_state
from tests.integration.conftest import StateWatcher, wait_matching

pytestmark = pytest.mark.integration

ROBOT = "robot_server.main"


def _robot(launcher, endpoint, tmp_path, *extra):
    return launcher.start("robot", ROBOT, "--zenoh.listen", endpoint, "--out", str(tmp_path), "--rerun", "off",
                          "--associator", str(tmp_path / "assoc.npz"), "--summary", str(tmp_path / "summary.json"),
                          "--status-every-s", "1", *extra)


def _operator(launcher, endpoint, tmp_path, name="operator", *extra):
    return launcher.start(name, "operator_client.main", "--zenoh.connect", endpoint, "--no-keyboard",
                          "--summary", str(tmp_path / f"{name}.json"), *extra)


def test_loss_half_fills_half_the_ticks(launcher, endpoint, tmp_path):
    robot = _robot(launcher, endpoint, tmp_path, "--via-netem")
    robot.wait_for("robot: listening", 60)
    netem = launcher.start("netem", "netem.main", "--loss-rate", "0.5", "--seed", "3", "--zenoh.connect", endpoint,
                           "--summary", str(tmp_path / "netem.json"))
    netem.wait_for("netem:", 30)
    time.sleep(0.5)
    op = _operator(launcher, endpoint, tmp_path, "operator", "--duration-s", "8")
    assert op.popen.wait(60) == 0, op.text()
    time.sleep(0.3)
    assert netem.stop() == 0 and robot.stop(60) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    n = json.loads((tmp_path / "netem.json").read_text())
    assert 0.4 < n["loss_rate_observed"] < 0.6
    assert s["accepted"] == n["forwarded"] and s["rejected"] == {}
    ticks = s["ticks"]
    assert sum(ticks.values()) == sum(seg[2] for seg in s["source_segments"])
    # while the operator sends: about half the ticks fresh, half filled
    active = [seg for seg in s["source_segments"] if seg[0] != "rest"]
    filled = sum(seg[2] for seg in active if seg[0] in ("last", "recalled"))
    fresh = sum(seg[2] for seg in active if seg[0] == "fresh")
    assert 0.35 < filled / (filled + fresh) < 0.65, s["source_segments"]
    assert s["collision_points"] == 0


def test_killed_client_goes_last_recalled_rest_and_restart_resumes(launcher, endpoint, tmp_path, connect):
    robot = _robot(launcher, endpoint, tmp_path, "--brain.hold-s", "1.0", "--brain.rest-s", "3.0")
    robot.wait_for("robot: listening", 60)
    watcher = StateWatcher(connect(), key_robot_state())
    op = _operator(launcher, endpoint, tmp_path, "operator")
    op.wait_for("publishing", 60)
    assert watcher.wait(lambda t, s: s["source"] == "fresh", 10) is not None
    time.sleep(3.0)  # learn some associations
    os.kill(op.popen.pid, signal.SIGKILL)
    killed = time.monotonic()
    op.popen.wait(5)
    time.sleep(5.0)
    after = [(t - killed, s["source"]) for t, s in watcher.snapshot() if t > killed + 0.25]
    order = []
    for _, src in after:
        if not order or order[-1] != src:
            order.append(src)
    assert order[:3] == ["last", "recalled", "rest"], after
    first_rest = next(t for t, src in after if src == "rest")
    assert 2.7 < first_rest < 3.8
    op2 = _operator(launcher, endpoint, tmp_path, "operator2")
    op2.wait_for("publishing", 60)
    started = time.monotonic()
    got = watcher.wait(lambda t, s: t > started and s["source"] == "fresh", 5)
    assert got is not None and got[0] - started < 1.0
    assert robot.popen.poll() is None
    op2.stop()
    assert robot.stop(60) == 0


def test_hostile_frames_are_counted_and_ignored(launcher, endpoint, tmp_path, connect):
    robot = _robot(launcher, endpoint, tmp_path)
    robot.wait_for("robot: listening", 60)
    session = connect()
    watcher = StateWatcher(session, key_robot_state())
    pub = session.declare_publisher(key_operator_style())
    wait_matching(pub)
    good = StyleFrame("default", 7, 0, time.time_ns(), np.zeros(30), np.zeros(16))
    d = msgpack.unpackb(good.encode())
    payloads = {
        "malformed": b"\xc1\xff garbage",
        "non_finite": msgpack.packb({**d, "z_g": np.full(30, np.nan, "<f4").tobytes()}),
        "bad_size": msgpack.packb({**d, "z_g": np.zeros(7, "<f4").tobytes()}),
        "too_large": b"\x00" * 100_000,
        "version": msgpack.packb({**d, "v": 0}),
    }
    for payload in payloads.values():
        for _ in range(3):
            pub.put(payload)
            time.sleep(0.02)
    for seq in range(1, 20):  # valid frames still work afterwards
        pub.put(StyleFrame("default", 7, seq, time.time_ns(), np.zeros(30), np.zeros(16)).encode())
        time.sleep(0.03)
    assert watcher.wait(lambda t, s: s["source"] == "fresh", 5) is not None
    time.sleep(0.5)
    assert robot.popen.poll() is None
    assert robot.stop(60) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    for reason in payloads:
        assert s["rejected"].get(reason) == 3, s["rejected"]
    assert s["accepted"] >= 15
    pub.undeclare()


def test_live_fill_decisions_match_the_offline_masks(launcher, endpoint, tmp_path):
    """One dropout condition through the three real processes finds the frames the offline experiment drops."""
    from experiments.dropout import reception_mask

    robot = _robot(launcher, endpoint, tmp_path, "--via-netem", "--log-seqs")
    robot.wait_for("robot: listening", 60)
    netem = launcher.start("netem", "netem.main", "--loss-rate", "0.5", "--seed", "11", "--zenoh.connect", endpoint)
    netem.wait_for("netem:", 30)
    time.sleep(0.5)
    op = _operator(launcher, endpoint, tmp_path, "operator", "--duration-s", "5")
    assert op.popen.wait(60) == 0
    time.sleep(0.3)
    netem.stop()
    robot.stop(60)
    run = int(json.loads((tmp_path / "operator.json").read_text())["run"], 16)
    s = json.loads((tmp_path / "summary.json").read_text())
    got = sorted(q for r, q in s["accepted_seqs"] if int(r, 16) == run)
    sent = json.loads((tmp_path / "operator.json").read_text())["frames_sent"]
    mask = reception_mask(0.5, seed=11, replica=run, frames=sent)
    first = got[0]  # frames put before the route existed never reached netem (the mask's forced frame 0 with them)
    expected = [q for q in range(first, sent) if mask[q]]
    assert got == expected
