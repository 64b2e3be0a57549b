import warnings

import mujoco
import numpy as np
import pytest

from robot_server.brain import rest_pose
from robot_server.retarget import JOINT_NAMES, JointLimits, Retargeter, forward, retarget_batch
from robot_server.safety import JointSafety
from robot_server.sim import ASSETS, SimRobot, scene_path
from shared.data.synth_gestures import STYLES, GestureSynth, Segment, Subject
from shared.errors import ConfigError


def _angles(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1)))


@pytest.mark.parametrize("scene", sorted(p.name for p in ASSETS.iterdir() if (p / "scene.xml").exists()))
def test_every_scene_steps_one_second_without_warnings(scene):
    robot = SimRobot(scene)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(30):
            robot.step_tick(robot.data.ctrl.copy())
    assert all(w.number == 0 for w in robot.data.warning), [w.number for w in robot.data.warning]
    assert robot.physics_hz >= 500
    assert np.isfinite(robot.data.qpos).all()


def test_model_layout_menagerie_style():
    robot = SimRobot()
    assert tuple(robot.actuators) == JOINT_NAMES
    assert mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0
    limits = robot.limits()
    np.testing.assert_allclose(limits.lower, JointLimits.default().lower)
    np.testing.assert_allclose(limits.upper, JointLimits.default().upper)
    for folder in ASSETS.iterdir():
        if folder.is_dir():
            assert {"scene.xml", "README.md", "LICENSE"} <= {p.name for p in folder.iterdir()}


def test_unknown_robot_and_keyframe_are_clear_errors():
    with pytest.raises(ConfigError, match="Available robots"):
        scene_path("r2d2")
    with pytest.raises(ConfigError, match="Keyframe 'sit' does not exist"):
        SimRobot(keyframe="sit")


@pytest.mark.parametrize("style", STYLES)
def test_retarget_then_fk_reproduces_reachable_directions(style):
    feats = GestureSynth().clip([Segment(style, 2.0)], Subject(), np.random.default_rng(0), noisy=False).features()
    rt = Retargeter()
    reachable = 0
    for x in feats[::3]:
        fk = forward(rt(x)).reshape(2, 3, 3)
        if rt.clipped:
            continue
        reachable += 1
        v = x.reshape(2, 3, 3)
        assert _angles(fk[:, :2], v[:, :2]).max() < 2.0  # upper arms and forearms: within 2 degrees
        # the 1-DOF wrist reaches the hand's component in the elbow's plane: the error is no more than its
        # out-of-plane angle
        normal = np.cross(v[:, 0], v[:, 1])
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-9)
        out_of_plane = np.degrees(np.arcsin(np.abs(np.sum(v[:, 2] * normal, axis=-1))))
        assert (_angles(fk[:, 2], v[:, 2]) <= out_of_plane + 2.0).all()
    assert reachable >= 0.7 * len(feats[::3])


def test_mujoco_fk_matches_analytic_fk():
    robot = SimRobot()
    q = Retargeter()(GestureSynth().clip([Segment("point", 2.0)], Subject(), np.random.default_rng(1),
                                         noisy=False).features()[40])
    robot.data.qpos[robot.qpos_adr] = q
    mujoco.mj_kinematics(robot.model, robot.data)
    tip = robot.data.site("hand_tip_r").xpos
    shoulder = robot.data.body("upper_arm_r").xpos
    v = forward(q).reshape(2, 3, 3)[1] @ np.array([[0, 0, 1], [-1, 0, 0], [0, 1, 0]]).T  # torso -> world
    expected = shoulder + 0.28 * v[0] + 0.25 * v[1] + 0.07 * v[2]
    np.testing.assert_allclose(tip, expected, atol=1e-6)


def test_rest_pose_touches_nothing_and_tracks_targets():
    robot = SimRobot()
    q = Retargeter()(rest_pose())
    for _ in range(45):
        robot.step_tick(q)
    assert robot.contacts.as_dict() == {"table": 0, "audience": 0, "self": 0}
    assert np.abs(robot.qpos - q).max() < 0.05


def test_arm_into_table_counts_contacts():
    robot = SimRobot()
    down_forward = np.tile([0.0, -0.55, 0.835], 6)  # reach forward and down into the table top
    safety = JointSafety(robot.limits(), robot.qpos)
    for _ in range(60):
        robot.step_tick(safety(Retargeter()(down_forward)))
    assert robot.contacts.table > 0


def test_joint_safety_limits_and_velocity():
    lim = JointLimits.default()
    safety = JointSafety(lim, np.zeros(12))
    out = safety(np.full(12, 10.0))
    assert (out <= lim.upper).all()
    assert np.abs(out).max() <= 4.0 / 30 + 1e-12
    assert safety.limited == 1
    nan = safety(np.full(12, np.nan))
    assert np.isfinite(nan).all()


@pytest.mark.parametrize(("flags", "message"), [
    (["--tick-hz", "-5"], "--tick-hz must be positive, got -5"),
    (["--max-joint-speed-rad-s", "nan"], "--max-joint-speed-rad-s must be positive"),
    (["--brain.hold-s", "2", "--brain.rest-s", "1"], "--brain.rest-s (1) must be at least --brain.hold-s (2)"),
    (["--brain.style-smoothing-s", "-0.1"], "--brain.style-smoothing-s must be a time of at least 0 s"),
    (["--search.elite", "40"], "--search.elite must lie in [1, --search.population = 32]"),
    (["--search.budget-ms", "0"], "--search.budget-ms must be positive"),
    (["--brain.gap-measurement-noise", "1e-5", "0"], "--brain.gap-measurement-noise needs positive values"),
    (["--brain.gap-gp-ells", "4", "0"], "--brain.gap-gp-ells needs positive length scales [steps], got (4.0, 0.0)"),
    (["--brain.reanchor-keep", "1"], "--brain.reanchor-keep must be in [0, 1), got 1.0"),
    (["--brain.recall-sharpness", "0"], "--brain.recall-sharpness must be positive (or None to recall the best node"),
    (["--brain.recall-min-hits", "0"], "--brain.recall-min-hits must be at least 1, got 0"),
])
def test_out_of_range_robot_flags_are_one_clear_line_and_exit_2(flags, message, capsys):
    from robot_server.main import main

    assert main([*flags, "--duration-s", "1", "--rerun", "off"]) == 2
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("plbm-robot: error: ") and message in last, last
    assert "Traceback" not in err


@pytest.mark.parametrize(("flags", "message"), [
    (["--state-hz", "0"], "--state-hz must be positive"),
    (["--duration-s", "-1"], "--duration-s must be positive"),
    (["--summary", "/proc/plbm/summary.json"], "--summary /proc/plbm/summary.json: cannot write there"),
])
def test_out_of_range_server_flags_are_one_clear_line_and_exit_2(flags, message, capsys):
    from robot_server.main import main

    assert main([*flags, "--rerun", "off"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith(f"plbm-robot: error: {message}"), last


def test_the_robot_never_overwrites_an_associator_file_it_cannot_use(tmp_path):
    from robot_server.main import load_associator
    from shared.associator import Associator, AssociatorConfig

    log: list[str] = []
    notes = tmp_path / "notes.txt"
    notes.write_text("a user's file, not an associator")
    with pytest.raises(ConfigError, match="does not overwrite a file it cannot read"):
        load_associator(notes, (16, 16, 30), log.append)
    assert notes.read_text() == "a user's file, not an associator"
    other = Associator(AssociatorConfig(sizes=(8, 8, 20)))
    other.learn([np.ones(8), np.ones(8), np.ones(20)])
    path = other.save(tmp_path / "assoc.npz")
    fresh = load_associator(path, (16, 16, 30), log.append)
    assert fresh.n == 0 and not path.exists()  # afresh, and the robot's next save writes a new file there
    kept = tmp_path / "assoc.sizes-8-8-20.npz"
    assert Associator.load(kept).n == 1 and str(kept) in log[-1]


def _sweep(n=90):
    """The right arm lifted sideways from hanging, through horizontal (the shoulder's singularity: the upper arm
    along the pitch axis) to 30 degrees above it, the forearm bent forward and turning: limb directions (n, 18)."""
    base = rest_pose()
    out = []
    for t in np.linspace(0.0, 1.0, n):
        a = np.radians(-90.0 + 120.0 * t)  # the upper arm's elevation, torso frame (x right, y up, z forward)
        upper = np.array([np.cos(a), np.sin(a), 0.05])
        b = np.radians(40.0 * t)
        fore = np.array([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), 1.0]) + np.array([0.0, np.sin(b), 0.0])
        pose = base.copy()
        pose[9:] = np.concatenate([v / np.linalg.norm(v) for v in (upper, fore, fore)])
        out.append(pose)
    return np.asarray(out)


def test_retargeting_keeps_the_arm_on_its_branch_through_the_singularity():
    """A slow, smooth arm motion through the shoulder's singularity gives joint targets without a jump (a branch
    flip would be a step of 2-4 rad), reaching the directions asked for wherever the limits allow."""
    poses = _sweep()
    rt = Retargeter()
    q = np.stack([rt(p) for p in poses])
    turn = np.arccos(np.clip(np.sum(poses[1:, 9:12] * poses[:-1, 9:12], axis=1), -1.0, 1.0)).max()
    assert turn < 0.03  # the motion is slow: 1.4 degrees a frame at most
    steps = np.abs(np.diff(q, axis=0)).max()
    assert steps < 0.5, steps  # the joints too: a branch flip was 3.1 rad here; near the singularity the pitch and
    # the yaw turn together (0.43 rad a frame), the rotation of the forearm about the upper arm the pose asks for
    errors = [_angles(forward(qi).reshape(2, 3, 3)[1, :2], p.reshape(2, 3, 3)[1, :2]).max()
              for qi, p in zip(q, poses, strict=True)]
    assert np.median(errors) < 0.5 and max(errors) < 4.0  # degrees: exact away from it, near it a glide


def test_the_batched_retargeting_starts_from_the_given_angles():
    """The search's candidates are retargeted from the robot's current arm angles: the same branch as the live
    retargeter's, frame by frame, for a pose both branches reach."""
    poses = _sweep()
    rt = Retargeter()
    for p in poses[:60]:
        expected = rt.arms
        q_live = rt(p)
        q_batch = retarget_batch(p[None], JointLimits.default(), expected)[0]
        np.testing.assert_allclose(q_batch, q_live, atol=1e-9)


def test_the_status_line_says_when_the_ticks_fall_behind_the_rate():
    """The robot's status line gives the slowest tick and the latest wake-up since the last line, and says in words
    when the ticks fell more than a period behind (a machine whose cores are busy)."""
    from robot_server.status import status_timing

    on_time = status_timing(4.21, 0.3, 1 / 30)
    assert on_time == "slowest tick 4.2 ms, latest wake-up 0.3 ms"
    assert "behind the tick rate" in status_timing(4.2, 41.0, 1 / 30)
    assert "behind" not in status_timing(4.2, 30.0, 1 / 30)  # late, but within a period


def test_the_status_line_tells_of_frames_that_came_in_bursts_only_when_many_did():
    from robot_server.status import burst_note

    assert burst_note(1, 150) == "" and burst_note(0, 0) == ""  # a frame just after its tick now and then
    assert burst_note(38, 150) == ("; 38 of the 150 frames came in bursts, the older unused (a link losing packets? "
                                   "docs/deployment.md)")


def test_the_robot_says_once_when_the_operators_frames_stop_for_the_rest_time_and_when_they_return():
    from robot_server.status import Silence

    s = Silence(rest_s=4.0)
    assert s.update(0.0, False) is None  # no frame ever: nothing stopped
    assert s.update(1.0, True) is None
    assert [s.update(t, False) for t in (2.0, 4.9)] == [None, None]  # holding, recalling: within the rest time
    assert s.update(5.0, False) == "no frame from the operator for 4 s: the arms rest until frames come back"
    assert s.update(9.0, False) is None  # said once
    assert s.update(12.5, True) == "the operator's frames are back after 11.5 s"
    assert s.update(12.6, True) is None
