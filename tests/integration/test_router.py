"""Sessions through a Zenoh router: every process a client of `plbm-router`, nothing crosses sessions."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from experiments.launch import free_port
from experiments.scale import run_scale

pytestmark = pytest.mark.integration


def test_two_sessions_through_one_router_stay_apart(tmp_path):
    r = run_scale((1, 2), seconds=5.0, out=tmp_path)
    for row in r["results"]:
        assert row["frames_wrong_session"] == 0
        assert row["frames_accepted"] >= 0.8 * row["frames_sent"] > 0  # the router delivered nearly every frame
        assert row["transport_ms_p50"] < 5.0
        assert row["robot_cpu_pct_per_session"] > 0 and 0 < row["machine_cpu_pct"] <= 100
        assert row["run_queue_wait_ms_per_s"] >= 0
        assert 0 < row["operator_put_ms_p99"] < 50.0
        assert row["age_at_use_ms_p50"] > row["transport_ms_p50"]  # capture -> tick holds the transport and more
        assert row["age_at_use_ms_p99"] >= row["age_at_use_ms_p50"]
    assert r["checks"]["no_frame_crossed_sessions"]
    assert r["results"][0]["p99_over_one"] == 1.0 and r["sessions_within_2x"] in (1, 2)
    one = r["results"][0]  # pooled over one session's frames: that session's own p99
    assert abs(one["transport_ms_p99"] - one["transport_ms_p99_worst_session"]) <= 0.002
    assert r["results"][1]["transport_ms_p99_worst_session"] > 0


def test_the_probes_hear_every_sessions_frames_and_their_own_messages_through_the_router(tmp_path):
    """`--probes`: a passive listener ages every frame the operator published and the idle probe's messages; neither
    reaches a robot (no frame crosses sessions)."""
    r = run_scale((1,), seconds=5.0, out=tmp_path, probes=True)
    row = r["results"][0]
    assert row["frames_wrong_session"] == 0 and row["frames_accepted"] >= 0.8 * row["frames_sent"] > 0
    assert row["listener_frames"] >= 0.8 * row["frames_sent"]  # the operator's frames, heard beside the robot
    assert row["probe_messages"] >= 60  # 30 Hz for most of the 5 s
    for key in ("listener_ms_p50", "listener_ms_p99", "probe_ms_p50", "probe_ms_p99"):
        assert 0 < row[key] < 50.0, (key, row[key])


def test_the_raw_zenoh_baselines_of_the_transport_bench_measure_every_frame():
    """The bench's baselines: the ping-pong and the one-way stamp, each a short run between two real processes."""
    from experiments.transport import zenoh_oneway, zenoh_ping

    oneway = zenoh_oneway(n=40, interval_s=0.01)
    ping = zenoh_ping(n=40, interval_s=0.01, spin=False)
    assert len(oneway) == 40 and len(ping) >= 38
    for sample in (oneway, ping):
        assert np.all(sample > 0) and np.median(sample) < 20.0


def test_a_mesh_of_two_site_routers_carries_a_session_and_says_who_connected(launcher, tmp_path):
    """docs/deployment.md's multi-site layout: the robot a client of its site's router, the operator a client of
    another router that connects to the first (every link checked by user and password). The frames cross both
    routers, and each router's log names who connected and from where."""
    creds = tmp_path / "credentials.txt"
    creds.write_text("robot:robotpw\noperator:oppw\nsite-a:sitepw\nsite-b:sitepw\n")

    def conf(name: str, user: str, password: str, dictionary: bool = False) -> str:
        auth = {"user": user, "password": password, **({"dictionary_file": str(creds)} if dictionary else {})}
        (tmp_path / name).write_text(json.dumps({"transport": {"auth": {"usrpwd": auth}}}))
        return str(tmp_path / name)

    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    site_a = launcher.start("router-a", "router.main", "--zenoh.listen", a, "--summary", str(tmp_path / "a.json"),
                            "--zenoh.zenoh-config", conf("a.json5", "site-a", "sitepw", dictionary=True))
    site_a.wait_for("router: router", 30)
    site_b = launcher.start("router-b", "router.main", "--zenoh.listen", b, "--zenoh.connect", a,
                            "--zenoh.zenoh-config", conf("b.json5", "site-b", "sitepw", dictionary=True))
    site_b.wait_for("router: router", 30)
    site_a.wait_for("(0 clients, 0 peers, 1 router)", 30)  # the mesh is up
    out = tmp_path / "robot"
    robot = launcher.start("robot", "robot_server.main", "--session", "lobby", "--zenoh.mode", "client",
                           "--zenoh.connect", a, "--zenoh.zenoh-config", conf("robot.json5", "robot", "robotpw"),
                           "--out", str(out), "--rerun", "off", "--associator", str(out / "assoc.npz"),
                           "--summary", str(out / "summary.json"))
    robot.wait_for("robot: listening", 60)
    site_a.wait_for("(1 client, 0 peers, 1 router)", 30)
    assert "router: client" in site_a.text() and "connected from tcp/127.0.0.1:" in site_a.text()
    operator = launcher.start("operator", "operator_client.main", "--session", "lobby", "--zenoh.mode", "client",
                              "--zenoh.connect", b, "--zenoh.zenoh-config", conf("op.json5", "operator", "oppw"),
                              "--no-keyboard", "--duration-s", "4")
    assert operator.popen.wait(60) == 0, operator.text()
    assert "router: client" in site_b.text() and "(1 client, 0 peers, 1 router)" in site_b.text()
    time.sleep(0.3)
    robot.stop(60)
    got = json.loads((out / "summary.json").read_text())
    assert got["accepted"] > 30 and got["ticks"]["fresh"] > 30 and not got["rejected"]  # across both routers
    assert site_a.stop(30) == 0
    summary = json.loads((tmp_path / "a.json").read_text())
    assert summary["connections_seen"] == {"client": 1, "peer": 0, "router": 1}
    assert summary["peak_connected"]["client"] == 1


def test_a_restarted_router_is_connected_to_again_and_the_frames_resume(launcher, tmp_path):
    """A site's router stops and starts again on its address: the robot and the operator, its clients, say they
    lost it, Zenoh connects them again by itself, and the operator's later frames reach the robot."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    client = ("--session", "lobby", "--zenoh.mode", "client", "--zenoh.connect", endpoint)
    router = launcher.start("router-1", "router.main", "--zenoh.listen", endpoint)
    router.wait_for("router: router", 30)
    out = tmp_path / "robot"
    robot = launcher.start("robot", "robot_server.main", *client, "--out", str(out), "--rerun", "off",
                           "--associator", str(out / "assoc.npz"), "--summary", str(out / "summary.json"),
                           "--log-seqs")
    robot.wait_for("robot: listening", 60)
    operator = launcher.start("operator", "operator_client.main", *client, "--no-keyboard", "--duration-s", "16",
                              "--summary", str(tmp_path / "operator.json"))
    operator.wait_for("operator: a robot is subscribed", 60)
    time.sleep(3.0)
    assert router.stop(30) == 0
    robot.wait_for("left; Zenoh connects again once it is back", 15)
    operator.wait_for("left; Zenoh connects again once it is back", 15)
    time.sleep(1.0)
    again = launcher.start("router-2", "router.main", "--zenoh.listen", endpoint)
    again.wait_for("(2 clients, 0 peers, 0 routers)", 30)  # both came back by themselves
    assert operator.popen.wait(60) == 0, operator.text()
    time.sleep(0.3)
    robot.stop(60)
    got = json.loads((out / "summary.json").read_text())
    sent = json.loads((tmp_path / "operator.json").read_text())["frames_sent"]
    seqs = sorted(q for _, q in got["accepted_seqs"])
    gaps = np.diff(seqs)
    assert gaps.max() >= 30  # the outage: at least a second of frames went nowhere
    after = [q for q in seqs if q > seqs[int(np.argmax(gaps))]]
    assert len(after) > 60 and max(after) >= sent - 15  # two seconds and more after it, up to the operator's end
    lines = [line for line in robot.text().splitlines() if line.startswith("robot: router ")]
    assert [line.split()[-1] if "left" not in line else "left" for line in lines] == [endpoint, "left", endpoint]
