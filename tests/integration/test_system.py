"""The three real processes on loopback: loss through netem, and the live loss decisions against the offline ones.

Killing and restarting processes, bursts and hostile frames are the fault campaign's cases (test_faults.py)."""

from __future__ import annotations

import json
import re
import time

import pytest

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
    # every fresh frame of the synthetic operator (both arms always seen) is learned from
    assert s["associator"]["learned_frames"] == fresh and s["associator"]["not_learned_arms_unseen"] == 0
    # the operator hears the robot's state and says what share of its frames the robot took
    o = json.loads((tmp_path / "operator.json").read_text())
    assert o["robot"]["states"] > 20 and 0.4 < o["robot"]["frames_taken_frac"] < 0.6, o["robot"]
    assert re.search(r"operator: the robot took \d+ of the \d+ frames sent since the last line", op.text())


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


def test_tick_hz_reaches_the_watchdog(launcher, endpoint, tmp_path):
    """`plbm-robot --tick-hz 60`: the hold and rest times stay in seconds (one config owns the rate)."""
    robot = _robot(launcher, endpoint, tmp_path, "--tick-hz", "60", "--brain.hold-s", "0.5", "--brain.rest-s", "2.0")
    robot.wait_for("robot: listening", 60)
    assert "a replan has 12.5 ms (hard limit 15.0) at 60 Hz" in robot.text()  # the search fits a 16.7 ms tick
    op = _operator(launcher, endpoint, tmp_path, "operator", "--duration-s", "3")
    assert op.popen.wait(60) == 0
    time.sleep(3.0)
    assert robot.stop(60) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert (s["tick_hz"], s["hold_s"], s["rest_s"]) == (60.0, 0.5, 2.0)
    clock = s["operator_clock"]  # asked every 2 s; one machine, one clock: nothing to correct
    assert clock["exchanges"] >= 1 and clock["applied_ms"] == 0.0 and clock["bound_ms"] < 50, clock
    segments = s["source_segments"]
    last_fresh = max(k for k, seg in enumerate(segments) if seg[0] == "fresh")
    after = segments[last_fresh + 1 :]
    filled = sum(seg[2] for seg in after if seg[0] in ("last", "recalled"))
    assert after[-1][0] == "rest" and abs(filled - 2.0 * 60) <= 2, after  # rest_s at 60 Hz: 120 ticks, not 60
    held = after[0]
    assert held[0] == "last" and abs(held[2] - 0.5 * 60) <= 2, after  # hold_s: 30 ticks


def test_an_operator_whose_clock_runs_5_s_ahead_gets_its_latency_measured_right(launcher, endpoint, tmp_path, connect):
    """Across two machines the frames' stamps are on the operator's clock: the robot asks that clock and corrects by
    it. Here the test plays an operator 5 s ahead of this machine, frames and clock replies alike."""
    import numpy as np
    import zenoh

    from shared.models.bundle import Models
    from shared.wire import StyleFrame, encode_clock, key_operator_clock, key_operator_style
    from tests.integration.conftest import wait_matching

    ahead_ns, run = 5_000_000_000, 0x5EC
    models = Models.load()
    robot = _robot(launcher, endpoint, tmp_path)
    robot.wait_for("robot: listening", 60)
    session = connect()
    queryable = session.declare_queryable(
        key_operator_clock(), lambda q: q.reply(q.key_expr, encode_clock(run, time.time_ns() + ahead_ns)))
    pub = session.declare_publisher(key_operator_style(), congestion_control=zenoh.CongestionControl.DROP)
    wait_matching(pub)
    z_g, z_f = np.zeros(models.gesture_encoder.style_size), np.zeros(models.face_encoder.style_size)
    for seq in range(90):
        captured = time.time_ns() + ahead_ns
        pub.put(StyleFrame("default", run, seq, captured, z_g, z_f).encode(lambda: time.time_ns() + ahead_ns))
        time.sleep(1 / 30)
    robot.wait_for("ms ahead of this one", 30)
    assert robot.stop(60) == 0
    queryable.undeclare()
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["accepted"] == 90 and s["operator_clock"]["applied_ms"] == pytest.approx(5000.0, abs=5.0), s
    assert s["frames_awaiting_clock"] <= 10  # the frames before the run's first reply: none of their figures
    bound = s["operator_clock"]["bound_ms"]  # a correction is right within its bound, no closer
    for figure in (s["latency_ms"], s["stages_ms"]["transport"], s["age_at_use_ms"]):
        assert -bound <= figure["p50"] < 50.0 and figure["max"] < 200.0, s  # not 5000 ms, nor below its bound
    said = r"robot: the operator's clock is (4999|500\d)\.\d ms ahead of this one \(within [0-9.]+ ms\); the timing"
    assert re.search(said, robot.text())  # the exit summary's line for a person


def test_the_operator_says_whether_a_robot_listens(launcher, endpoint, tmp_path):
    """Zenoh's matching status: the operator warns while no robot is subscribed to its key, and says when one is."""
    op = launcher.start("operator", "operator_client.main", "--zenoh.listen", endpoint, "--no-keyboard",
                        "--duration-s", "120", "--summary", str(tmp_path / "operator.json"))
    op.wait_for("no robot is subscribed", 60)
    robot = launcher.start("robot", ROBOT, "--zenoh.connect", endpoint, "--zenoh.listen", "tcp/127.0.0.1:0",
                           "--out", str(tmp_path), "--rerun", "off", "--associator", str(tmp_path / "assoc.npz"),
                           "--summary", str(tmp_path / "summary.json"))
    op.wait_for("a robot is subscribed", 60)
    assert robot.stop(60) == 0
    op.wait_for("any more", 30)
    assert op.stop() == 0


def test_a_person_on_video_drives_the_arms_and_the_head(launcher, endpoint, tmp_path):
    """The real tracker in the operator on the committed clip of a real person, the robot on the other end."""
    pytest.importorskip("mediapipe")
    from tests.conftest import REPO

    clip = REPO / "tests" / "data" / "video" / "singer_seated_640x360.mp4"
    robot = _robot(launcher, endpoint, tmp_path)
    robot.wait_for("robot: listening", 60)
    time.sleep(0.5)
    op = _operator(launcher, endpoint, tmp_path, "operator", "--skeleton", f"video:{clip}",
                   "--preview", str(tmp_path / "preview.mp4"))
    assert op.popen.wait(90) == 0, op.text()
    assert "ended after 125 frames; exiting" in op.text()  # the video's end: a message and a clean exit
    time.sleep(0.3)
    assert robot.stop(60) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    o = json.loads((tmp_path / "operator.json").read_text())
    assert o["tracker"]["tracked_frac"] >= 0.9 and o["tracker"]["face_frac"] >= 0.9
    tracker = o["tracker"]
    assert tracker["images"] == 125 and tracker["frames"] + tracker["images_dropped"] == 125
    # in real time: a busy machine drops images while the tracker works, and sends what it tracked
    assert o["frames_sent"] >= 30 and s["accepted"] == o["frames_sent"]
    assert s["head"]["frames_with_head"] >= 0.9 * s["accepted"]
    yaw, pitch = s["head"]["yaw_rad"], s["head"]["pitch_rad"]
    assert max(-yaw[0], yaw[1], -pitch[0], pitch[1]) > 0.03  # the neck moved with her head
    stages = s["stages_ms"]
    assert {"queue", "tracking", "encoding", "publish", "transport", "handover", "capture_to_command"} <= set(stages)
    assert stages["capture_to_command"]["p50"] > stages["tracking"]["p50"] > 5.0
    assert s["executed_collision_points"] == 0
    assert s["contacts_table"] == s["contacts_self"] == s["contacts_audience"] == 0
    assert (tmp_path / "preview.mp4").stat().st_size > 10_000


def test_the_demo_refuses_bad_flags_before_launching_and_names_a_process_that_failed(tmp_path):
    from experiments.demo import run_demo
    from shared.errors import ConfigError, PlbmError

    with pytest.raises(ConfigError, match=r"--loss-rate must lie in \[0, 1\], got 3"):
        run_demo(loss_rate=3.0, out=tmp_path / "bad")
    assert not (tmp_path / "bad").exists()  # nothing was launched
    failed = "operator exited with 2: plbm-operator: error: source 'video:/no/such.mp4'"
    with pytest.raises(PlbmError, match=re.escape(failed)):
        run_demo(duration_s=2.0, out=tmp_path / "s", video=False, skeleton="video:/no/such.mp4", log=lambda *_: None)
    assert json.loads((tmp_path / "s" / "summary.json").read_text())["exit_codes"]["operator"] == 2


def test_a_kinect_driver_on_the_tracker_key_drives_the_robot(launcher, endpoint, tmp_path, connect):
    """A real Kinect v2 capture published as SkeletonFrames with its tracking states (the right arm lost for 2 s of
    each pass, the left one too for the last second of it) through the operator's `--skeleton zenoh` to the robot:
    the frames go out, the lost arm rests and is said, the robot learns only from the frames whose arms were all
    seen, and recalls the gesture of those with both arms lost."""
    import numpy as np

    from shared.data.msrc import KINECT2, read_skeleton_csv
    from shared.wire import SkeletonFrame, key_tracker_skeleton
    from tests.conftest import REPO
    from tests.integration.conftest import wait_matching

    t_s, points, state = read_skeleton_csv(REPO / "tests" / "data" / "kinect" / "wavehand.csv")
    arm, other = ([KINECT2.joints.index(f"{n}{side}") for n in ("Elbow", "Wrist", "Hand", "HandTip", "Thumb")]
                  for side in ("Right", "Left"))
    robot = _robot(launcher, endpoint, tmp_path)
    robot.wait_for("robot: listening", 60)
    session = connect()
    pub = session.declare_publisher(key_tracker_skeleton())
    op = _operator(launcher, endpoint, tmp_path, "operator", "--skeleton", "zenoh", "--duration-s", "6",
                   "--status-every-s", "1")
    wait_matching(pub, 30)
    sent = 0
    while op.popen.poll() is None and sent < 30 * 20:
        k = sent % len(t_s)
        st, joints = state[k].astype(np.uint8), points[k].copy()
        if 30 <= k < 90:
            st[arm], joints[arm] = 0, np.nan
        if 60 <= k < 90:
            st[other], joints[other] = 0, np.nan
        pub.put(SkeletonFrame(time.time_ns(), joints, KINECT2.joints, st).encode() if sent != 60 else b"junk")
        sent += 1
        time.sleep(1 / 30)
    assert op.popen.wait(30) == 0, op.text()
    assert robot.stop(60) == 0
    o = json.loads((tmp_path / "operator.json").read_text())
    tracker = o["external_tracker"]
    assert tracker["frames"] >= 100 and tracker["untracked"] == 0, tracker
    assert 0.05 < tracker["arms_resting_frac"] < 0.4 and tracker["held_joints"] > 0, tracker
    assert 0 < o["frames_arms_away"] < o["frames_arms_unseen"] < o["frames_sent"], o
    assert tracker["rejected"] == {"malformed": 1} and "1 frame on plbm/default/tracker/skeleton rejected" in op.text()
    assert "your right arm out of the tracker's view: the robot's rests" in op.text()
    assert re.search(r"the tracker on plbm/default/tracker/skeleton: \d+ frames, 0 without both shoulders", op.text())
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["accepted"] >= 100 and s["rejected"] == {}
    a = s["associator"]
    assert a["learned_frames"] > 0 and a["not_learned_arms_unseen"] > 0 and a["recalled_arms_away"] > 0, a
    assert s["ticks"]["recalled"] >= a["recalled_arms_away"], s["ticks"]
    assert s["executed_collision_points"] == 0
