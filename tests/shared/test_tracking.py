"""The landmark mapping on what MediaPipe found in a real video (tests/data/video/landmarks.npz), without MediaPipe."""

from dataclasses import replace

import numpy as np
import pytest

from shared.data.synth_gestures import rest_pose
from shared.face_features import face_features
from shared.features import limb_lengths
from shared.skeleton import INDEX
from shared.tracking.landmarks import (
    EAR_L,
    EAR_R,
    ELBOW_R,
    NOSE,
    SHOULDER_L,
    WRIST_L,
    WRIST_R,
    Landmarks,
    face_68,
    head_angles,
    skeleton_from_pose,
    torso_axes_camera,
)
from shared.tracking.stream import OneEuro, SkeletonTracker, TrackingConfig
from tests.conftest import REPO

FIXTURE = REPO / "tests" / "data" / "video" / "landmarks.npz"


@pytest.fixture(scope="module")
def recorded() -> list[Landmarks]:
    z = np.load(FIXTURE)
    w, h = int(z["width"]), int(z["height"])

    def hand(a: np.ndarray) -> np.ndarray | None:
        return None if np.isnan(a).any() else a.astype(np.float64)

    return [Landmarks(w, h, z["pose_world"][k].astype(np.float64), z["pose_image"][k].astype(np.float64),
                      z["face"][k].astype(np.float64), hand(z["hand_left"][k]), hand(z["hand_right"][k]))
            for k in range(len(z["frame"]))]


def _rot_y(a: float) -> np.ndarray:
    """A turn about the camera's vertical axis (y down): positive turns a face looking at the camera towards the
    image's right, which is the person's left."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def test_the_pose_becomes_an_adult_skeleton_with_the_persons_sides(recorded):
    joints = np.stack([skeleton_from_pose(lm.pose_world)[0] for lm in recorded])
    upper_l, fore_l, hand_l, upper_r, fore_r, hand_r = limb_lengths(joints)
    for length in (upper_l, upper_r):
        assert 0.2 < length < 0.4
    for length in (fore_l, fore_r):
        assert 0.18 < length < 0.35
    assert 0.05 <= min(hand_l, hand_r) and max(hand_l, hand_r) < 0.15
    # y up: the shoulders above the hips, the head above the shoulders
    assert (joints[:, INDEX["ShoulderCenter"], 1] > joints[:, INDEX["HipCenter"], 1] + 0.3).all()
    assert (joints[:, INDEX["Head"], 1] > joints[:, INDEX["ShoulderCenter"], 1]).all()
    # she faces the camera: her left shoulder is on the image's right (+x)
    assert (joints[:, INDEX["ShoulderLeft"], 0] > joints[:, INDEX["ShoulderRight"], 0]).all()
    # MediaPipe's left wrist is the canonical left wrist
    lm = recorded[0]
    np.testing.assert_allclose(joints[0, INDEX["WristLeft"]], lm.pose_world[WRIST_L, :3] * [1, -1, -1])


def test_the_hand_model_sets_the_hand_direction(recorded):
    lm = recorded[0]
    assert lm.hand_right is not None
    plain, _ = skeleton_from_pose(lm.pose_world)
    down = np.array([0.0, 1.0, 0.0])  # camera axes: straight down in the image
    with_hand, _ = skeleton_from_pose(lm.pose_world, (None, down))
    wrist = with_hand[INDEX["WristRight"]]
    assert with_hand[INDEX["HandRight"], 1] < wrist[1]  # y up: the hand hangs below the wrist
    np.testing.assert_allclose(with_hand[INDEX["HandLeft"]], plain[INDEX["HandLeft"]])


def test_unseen_joints_are_held_briefly_then_their_arm_rests(recorded):
    cfg = TrackingConfig(hold_s=0.3, arm_rest_s=0.5)
    tracker = SkeletonTracker(cfg)
    lm = recorded[0]
    seen = tracker(lm, 0.0)
    assert seen.features is not None and seen.resting == ()
    hidden = lm.pose_world.copy()
    hidden[WRIST_L, 3] = 0.0  # the left wrist leaves the picture
    held = tracker(replace(lm, pose_world=hidden), 0.2)
    assert held.features is not None and held.held >= 1 and held.resting == ()
    # past the hold the arm glides from where it was to the rest pose; the right arm is the camera's throughout
    going = tracker(replace(lm, pose_world=hidden), 0.6)
    assert going.resting == ("left",) and going.features is not None
    np.testing.assert_allclose(going.features, held.features, atol=1e-9)
    halfway = tracker(replace(lm, pose_world=hidden), 0.85)
    rested = tracker(replace(lm, pose_world=hidden), 1.1)
    assert rested.features is not None and halfway.features is not None
    np.testing.assert_allclose(rested.features[:9], rest_pose()[:9], atol=1e-9)
    np.testing.assert_allclose(rested.features[9:], seen.features[9:], atol=1e-9)
    assert 0.2 < _angle(halfway.features[3:6], rest_pose()[3:6]) < _angle(seen.features[3:6], rest_pose()[3:6])
    np.testing.assert_allclose(limb_lengths(rested.joints[None])[:3], limb_lengths(seen.joints[None])[:3], atol=1e-9)
    back = tracker(lm, 1.2)  # seen again: the camera's at once
    assert back.resting == () and np.allclose(back.features, seen.features)
    assert tracker.stats.arms_resting == 3 and tracker.stats.untracked == 0
    # without a shoulder there is no torso to put the arms on: untracked
    no_shoulder = lm.pose_world.copy()
    no_shoulder[SHOULDER_L, 3] = 0.0
    tracker(replace(lm, pose_world=no_shoulder), 1.3)
    gone = tracker(replace(lm, pose_world=no_shoulder), 1.7)
    assert gone.features is None and np.isnan(gone.joints[INDEX["ShoulderLeft"]]).all() and gone.resting == ()
    assert tracker.stats.untracked == 1
    assert tracker(replace(lm, pose_world=None), 1.8) is None
    assert tracker.stats.no_person == 1


def test_an_arm_never_seen_is_at_rest_from_the_start(recorded):
    lm = recorded[0]
    hidden = lm.pose_world.copy()
    hidden[[ELBOW_R, WRIST_R], 3] = 0.0  # a desk webcam: the right arm below the picture from the first image
    t = SkeletonTracker()(replace(lm, pose_world=hidden), 0.0)
    assert t.features is not None and t.resting == ("right",)
    np.testing.assert_allclose(t.features[9:], rest_pose()[9:], atol=1e-9)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0)))


def test_one_person_is_kept_when_another_appears(recorded):
    tracker = SkeletonTracker(TrackingConfig(switch_m=0.25, switch_after_s=1.0))
    lm = recorded[0]
    assert tracker(lm, 0.0) is not None
    other = lm.pose_image.copy()
    other[:, 0] += 0.5  # somebody half an image to the right
    assert tracker(replace(lm, pose_image=other), 0.04) is None
    assert tracker.stats.switches_refused == 1
    assert tracker(lm, 0.08) is not None  # ours again
    assert tracker(replace(lm, pose_image=other), 1.2) is not None  # ours gone for over a second: the new one


def test_a_face_far_from_the_tracked_persons_head_is_refused(recorded):
    tracker = SkeletonTracker()
    lm = recorded[0]
    assert tracker(lm, 0.0).face is not None
    elsewhere = lm.face.copy()
    elsewhere[:, 0] += 0.4
    assert tracker(replace(lm, face=elsewhere), 0.04).face is None
    assert tracker.stats.faces_refused == 1


def test_the_face_mesh_becomes_the_68_point_layout(recorded):
    for lm in recorded:
        p = face_68(lm.face, lm.width, lm.height)
        assert p.shape == (68, 2)
        eye_r, eye_l = p[36:42].mean(axis=0), p[42:48].mean(axis=0)
        assert eye_r[0] < eye_l[0]  # the person's right eye on the image's left, as in the 68-point layout
        assert p[8, 1] == p[:17, 1].max()  # point 8 is the chin, the jaw's lowest
        assert p[30, 1] > eye_r[1] and p[57, 1] > p[33, 1]  # nose tip below the eyes, lower lip below the nose
        assert np.all(p[17:22, 1] < eye_r[1])  # brows above the eyes
        assert np.isfinite(face_features(p[None])).all()


def test_head_angles_follow_a_turn_and_a_nod(recorded):
    lm = recorded[0]
    world = lm.pose_world
    axes = torso_axes_camera(world)
    yaw0, pitch0 = head_angles(axes[2], axes)  # looking where the torso faces
    assert abs(yaw0) < 1e-9 and abs(pitch0) < 1e-9
    left = axes[2] * np.cos(0.4) - axes[0] * np.sin(0.4)  # turned 0.4 rad towards the person's left
    assert head_angles(left, axes)[0] == pytest.approx(0.4)
    down = axes[2] * np.cos(0.3) - axes[1] * np.sin(0.3)
    assert head_angles(down, axes)[1] == pytest.approx(0.3)
    # the face mesh, turned about the vertical: the yaw moves by about as much
    tracker = SkeletonTracker(TrackingConfig(head_neutral_s=0.0))
    base = tracker(lm, 0.0).head
    mesh = lm.face.copy()
    scale = np.array([lm.width, lm.height, lm.width])
    pts = mesh * scale
    centre = pts.mean(axis=0)
    turned = (pts - centre) @ _rot_y(0.35).T + centre
    fresh = SkeletonTracker(TrackingConfig(head_neutral_s=0.0))
    yaw = fresh(replace(lm, face=turned / scale), 0.0).head[0]
    assert yaw - base[0] == pytest.approx(0.35, abs=0.08)
    assert np.isfinite(world[[NOSE, EAR_L, EAR_R]]).all()


def test_one_euro_is_still_at_rest_and_follows_a_step():
    f = OneEuro(min_cutoff_hz=1.0, beta=0.3)
    assert all(f(0.2, t / 30) == pytest.approx(0.2) for t in range(30))
    out = [f(1.2, 1.0 + t / 30) for t in range(1, 31)]
    assert out[0] < 1.2 and out[-1] == pytest.approx(1.2, abs=0.02)  # smoothed, then there within a second
    noisy = np.random.default_rng(0).normal(0.0, 0.02, 300)
    g = OneEuro(1.0, 0.3)
    filtered = np.array([g(float(x), t / 30) for t, x in enumerate(noisy)])
    assert filtered[30:].std() < 0.5 * noisy[30:].std()  # jitter at rest is cut


def _kinect_joints():
    from shared.data.msrc import load_kinect2

    return load_kinect2(REPO / "tests" / "data" / "kinect" / "wavehand.csv").joints  # (156, 20, 3) [m], real


@pytest.mark.parametrize("unit", [1.0, 1000.0])  # metres, and the same skeleton in millimetres
def test_a_joint_a_glitch_puts_where_no_arm_can_be_is_not_believed_for_at_most_two_frames(unit):
    from shared.tracking.glitch import GlitchGate

    joints = _kinect_joints() * unit
    wrist, hand, elbow = INDEX["WristRight"], INDEX["HandRight"], INDEX["ElbowRight"]
    joints[30, [wrist, hand]] += np.array([0.0, 0.3, -0.25]) * unit  # a glitch: the wrist jumps 39 cm for a frame
    stretch = joints[45, wrist] - joints[45, elbow]
    joints[45, [wrist, hand]] += 0.15 * unit * stretch / np.linalg.norm(stretch)  # the forearm 15 cm longer
    joints[90:, [wrist, hand]] += np.array([0.0, 0.0, 0.45]) * unit  # a move no arm makes, that stays
    gate = GlitchGate()
    rejected = []
    for k, frame in enumerate(joints):
        taken = gate(frame, np.ones(len(frame), dtype=bool), k / 30.0)
        rejected += [(k, j) for j in np.flatnonzero(~taken)]
    want = [(k, j) for k in (30, 45, 90, 91) for j in sorted((wrist, hand))]
    assert rejected == want  # the glitch, the stretch, and the move until it is taken from where it is, nothing else
    assert gate.rejected == len(want)


def test_a_glitch_is_held_over_by_the_skeleton_hold_and_off_the_gate_it_is_followed():
    from shared.features import limb_vectors
    from shared.tracking.glitch import GlitchConfig
    from shared.tracking.stream import SkeletonHold

    clean = _kinect_joints()
    glitched = clean.copy()
    glitched[30, [INDEX["WristRight"], INDEX["HandRight"]]] += np.array([0.0, 0.3, -0.25])
    want = limb_vectors(clean)

    def features(hold: SkeletonHold) -> np.ndarray:
        return np.array([hold(frame, np.ones(20, dtype=bool), k / 30.0).features for k, frame in enumerate(glitched)])

    def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # per frame and limb [deg]
        return np.degrees(np.arccos(np.clip((a.reshape(-1, 6, 3) * b.reshape(-1, 6, 3)).sum(-1), -1.0, 1.0)))

    gated = angle(features(SkeletonHold(0.3, 0.5)), want)
    followed = angle(features(SkeletonHold(0.3, 0.5, GlitchConfig(enabled=False))), want)
    assert followed[30, 4] > 60.0  # the glitch in the right forearm
    assert gated[30].max() < 20.0  # the wrist where it was a frame before: one frame of the wave behind (13 deg)
    np.testing.assert_array_equal(np.delete(gated, 30, axis=0), np.delete(followed, 30, axis=0))


def test_a_glitch_gate_that_cannot_work_is_refused_naming_its_flag():
    from shared.errors import ConfigError
    from shared.tracking.glitch import GlitchConfig

    with pytest.raises(ConfigError, match=r"--tracker.mapping.glitch.speed-m-s must be positive, got -1"):
        GlitchConfig(speed_m_s=-1.0)
    with pytest.raises(ConfigError, match=r"--tracker.mapping.glitch.max-frames must be at least 1 \(--tracker"):
        GlitchConfig(max_frames=0)
