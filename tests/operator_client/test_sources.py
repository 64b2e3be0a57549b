"""The camera path without a camera or MediaPipe: a fake capture that fails, a fake tracker backend, the real
operator loop. The recorded landmarks (tests/data/video/landmarks.npz) stand in for MediaPipe's output."""

from __future__ import annotations

import time
import types

import numpy as np

import sensors.frames as camera
from operator_client.camera import LiveTracker, TrackerConfig, open_frames
from operator_client.loop import Decoupling, operator_loop
from operator_client.main import OperatorConfig, face_spec
from operator_client.sources import (
    FaceSource,
    LoopedFace,
    LoopedSkeleton,
    NoFace,
    SkeletonSource,
    TrackedFace,
    TrackedSkeleton,
    ZenohSkeleton,
)
from shared.data.playback import Playback
from shared.models.bundle import Models
from shared.models.encoder import FRAME_HZ
from shared.process import StopFlag
from shared.tracking.landmarks import Landmarks
from shared.wire import StyleFrame
from tests.conftest import REPO


class FakeCapture:
    """A camera that gives `good` images, then nothing."""

    def __init__(self, index: int, good: int = 40) -> None:
        self.left = good

    def isOpened(self) -> bool:
        return True

    def get(self, prop: int) -> float:
        return 30.0

    def read(self) -> tuple[bool, np.ndarray | None]:
        import time

        time.sleep(1 / 30)
        self.left -= 1
        return (True, np.zeros((360, 640, 3), np.uint8)) if self.left >= 0 else (False, None)

    def release(self) -> None:
        pass


class RecordedBackend:
    """Gives the recorded landmarks in turn, whatever the image."""

    def __init__(self) -> None:
        z = np.load(REPO / "tests" / "data" / "video" / "landmarks.npz")
        self.frames = [Landmarks(640, 360, z["pose_world"][k].astype(float), z["pose_image"][k].astype(float),
                                 z["face"][k].astype(float)) for k in range(len(z["frame"]))]
        self.k = 0

    def process(self, rgb: np.ndarray) -> Landmarks:
        self.k += 1
        return self.frames[self.k % len(self.frames)]

    def close(self) -> None:
        pass


class Replugged(FakeCapture):
    """A camera that gives 40 images, then nothing; opened again it is missing twice, then gives images again."""

    opened = 0

    def __init__(self, index: int, good: int = 40) -> None:
        Replugged.opened += 1
        super().__init__(index, good if Replugged.opened != 4 else 10_000)

    def isOpened(self) -> bool:
        return Replugged.opened not in (2, 3)


def test_a_camera_that_stops_is_opened_again_and_the_client_goes_on(monkeypatch):
    import cv2

    fake_cv2 = types.SimpleNamespace(VideoCapture=Replugged, CAP_PROP_FPS=cv2.CAP_PROP_FPS, resize=cv2.resize,
                                     INTER_AREA=cv2.INTER_AREA, cvtColor=cv2.cvtColor, COLOR_BGR2RGB=cv2.COLOR_BGR2RGB)
    monkeypatch.setattr(camera, "_cv2", lambda: fake_cv2)
    Replugged.opened = 0
    cfg = TrackerConfig(camera_fail_s=0.3, camera_retry_s=0.2)
    frames = camera.CameraFrames(0, cfg.camera_fail_s, cfg.width, retry_s=cfg.camera_retry_s)
    frames.start()
    tracker = LiveTracker(frames, cfg, backend=RecordedBackend())
    skeleton, face = TrackedSkeleton(tracker), TrackedFace(tracker, owned=False)
    sent: list[tuple[float, bytes]] = []
    log: list[str] = []
    op = OperatorConfig(skeleton="camera", duration_s=4.0)
    t0 = time.monotonic()
    try:
        stats = operator_loop(op, skeleton, face, Models.load(), lambda b: sent.append((time.monotonic() - t0, b)),
                              Decoupling([]), StopFlag(install=False), run=7, log=log.append)
        summary = skeleton.stats()["tracker"]
    finally:
        skeleton.close()
    assert stats.ended == "" and Replugged.opened == 4
    lost = next(i for i, line in enumerate(log) if "camera 0 gave no image for 0.3 s" in line)
    back = next(i for i, line in enumerate(log) if "camera 0 is back after" in line)
    assert lost < back and "opening it again every 0.2 s" in log[lost]
    assert summary["source_failures"] == 1 and 0.8 < summary["source_down_s"] < 2.5
    times = np.array([t for t, _ in sent])
    assert (np.diff(times) > 0.5).sum() == 1  # one gap: the camera's; frames before it and after it
    assert (times < times[np.argmax(np.diff(times))]).sum() >= 30 and (times > 3.0).sum() >= 15
    frames_out = [StyleFrame.decode(b) for _, b in sent]
    assert all(f.head is not None and f.pose is not None for f in frames_out)
    assert all(f.t_ns <= f.stamps["track"] <= f.stamps["tracked"] <= f.stamps["encoded"] for f in frames_out)
    assert frames_out[-1].z_f is not None  # the face style from the tracked face


def test_the_face_follows_a_camera_or_video_skeleton():
    assert face_spec(OperatorConfig(skeleton="camera:1")) == "camera:1"
    assert face_spec(OperatorConfig(skeleton="video:a.mp4")) == "video:a.mp4"
    assert face_spec(OperatorConfig(skeleton="file:a.bvh")) == "synthetic"
    assert face_spec(OperatorConfig(skeleton="camera", face="none")) == "none"


class BrokenCapture(FakeCapture):
    """A camera whose driver raises on the third read."""

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self.left <= 37:
            raise OSError("device disappeared")
        return super().read()


def test_a_camera_driver_that_raises_is_a_camera_that_stopped(monkeypatch):
    import cv2

    fake_cv2 = types.SimpleNamespace(VideoCapture=BrokenCapture, CAP_PROP_FPS=cv2.CAP_PROP_FPS, resize=cv2.resize,
                                     INTER_AREA=cv2.INTER_AREA)
    monkeypatch.setattr(camera, "_cv2", lambda: fake_cv2)
    frames = camera.CameraFrames(0, 1.0, 640, retry_s=0.1)
    frames.start()
    got = [frames.take(1.0) for _ in range(8)]  # each capture raises after three images; opened again, three more
    frames.close()
    assert sum(g is not None for g in got) >= 6 and frames.ended == ""
    assert frames.failures >= 2
    assert frames.notes()[0] == ("camera 0 failed (OSError: device disappeared); opening it again every 0.1 s")


def test_a_bad_tracker_width_is_refused():
    import pytest

    from shared.errors import ConfigError

    with pytest.raises(ConfigError, match="must be 64-4096 pixels"):
        open_frames("camera:0", TrackerConfig(width=0), loop=False)


def test_out_of_range_operator_flags_are_one_clear_line_and_exit_2(capsys):
    from operator_client.main import main

    for flags, message in ((["--fps", "0"], "--fps must be positive, got 0"),
                           (["--duration-s", "-1"], "--duration-s must be positive"),
                           (["--status-every-s", "0"], "--status-every-s must be positive")):
        assert main([*flags, "--no-keyboard"]) == 2
        err = capsys.readouterr().err
        assert err.strip().splitlines()[-1].startswith(f"plbm-operator: error: {message}"), err
        assert "Traceback" not in err


def test_the_operators_rate_is_over_its_publishing_time_not_its_start_up():
    from operator_client.loop import OperatorStats

    stats = OperatorStats(frames_sent=60, publishing_s=2.0)
    s = stats.summary(run=1, seconds=2.8)
    assert s["rate_hz"] == 30.0 and s["publishing_s"] == 2.0 and s["seconds"] == 2.8


def test_a_mirrored_camera_is_flipped_back_before_tracking(tmp_path):
    import cv2

    image = np.zeros((48, 128, 3), dtype=np.uint8)
    image[:, :32] = 255  # a bright band on the left of what the camera sends
    path = tmp_path / "band.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (128, 48))
    for _ in range(3):
        writer.write(image)
    writer.release()
    for mirrored, bright_left in ((False, True), (True, False)):
        frames = open_frames(f"video:{path}", TrackerConfig(width=64, mirrored=mirrored), loop=False)
        try:
            got = frames.take(5.0)
        finally:
            frames.close()
        assert got is not None
        seen = got[0].mean(axis=(0, 2))  # (64,) brightness across the tracked image, scaled to its width
        assert seen.shape == (64,) and (seen[:8].mean() > seen[-8:].mean() + 100) == bright_left


def test_a_video_starts_playing_once_the_trackers_models_are_loaded(tmp_path, monkeypatch):
    import cv2

    import operator_client.camera as operator_camera
    from operator_client.sources import SKELETON_SOURCES, make_source

    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for _ in range(30):
        writer.write(np.zeros((48, 64, 3), dtype=np.uint8))
    writer.release()

    def slow_backend(cfg: object) -> RecordedBackend:
        time.sleep(0.5)  # MediaPipe's graphs take about this long to load: 15 of the video's images
        return RecordedBackend()

    monkeypatch.setattr(operator_camera, "open_backend", slow_backend)
    ctx = {"tracker": TrackerConfig(width=64), "loop": False}
    skeleton = make_source(f"video:{path}", SKELETON_SOURCES, ctx)
    try:
        deadline = time.monotonic() + 10.0
        while not skeleton.ended and time.monotonic() < deadline:
            skeleton.wait(0.2)
            skeleton.read()
        tracker = skeleton.stats()["tracker"]
    finally:
        skeleton.close()
    assert tracker["images"] == 30 and tracker["images_dropped"] <= 6  # not the 15 played while the models loaded


class RestingSkeleton(LoopedSkeleton):
    """Recorded features whose arms are out of the camera's view (sent at rest) on frames 20-29."""

    def extras(self) -> dict[str, object]:
        return {"resting": ("left",) if 20 <= self.frame - 1 < 30 else ()}


def test_a_style_whose_window_held_an_unseen_arm_says_so():
    models = Models.load()
    window = models.gesture_encoder.config.window_frames
    rng = np.random.default_rng(0)
    skeleton = RestingSkeleton(rng.normal(size=(200, 18)), rate_hz=FRAME_HZ)  # recorded at 30 Hz, played fast
    sent: list[bytes] = []
    op = OperatorConfig(fps=200.0, duration_s=None)
    stop = StopFlag(install=False)

    def publish(b: bytes) -> None:
        sent.append(b)
        if len(sent) == 120:
            stop.set()

    stats = operator_loop(op, skeleton, NoFace(), models, publish, Decoupling([]), stop, run=7, log=lambda _: None)
    unseen = [StyleFrame.decode(b).arms_unseen for b in sent]
    # frame 20 is the first with an arm out of view; frame 29 the last, and the window holds it for window - 1 more
    assert [k for k, u in enumerate(unseen) if u] == list(range(20, 30 + window - 1))
    assert stats.frames_arms_unseen == 10 + window - 1


class AwaySkeleton(LoopedSkeleton):
    """Recorded features: the left arm out of view on frames 20-39, the right one too on frames 30-39."""

    def extras(self) -> dict[str, object]:
        k = self.frame - 1
        return {"resting": ("left",) * (20 <= k < 40) + ("right",) * (30 <= k < 40)}


def test_a_frame_with_both_arms_out_of_view_says_so():
    models = Models.load()
    skeleton = AwaySkeleton(np.random.default_rng(1).normal(size=(200, 18)))
    sent: list[bytes] = []
    stop = StopFlag(install=False)

    def publish(b: bytes) -> None:
        sent.append(b)
        if len(sent) == 80:
            stop.set()

    stats = operator_loop(OperatorConfig(fps=200.0, duration_s=None), skeleton, NoFace(), models, publish,
                          Decoupling([]), stop, run=7, log=lambda _: None)
    frames = [StyleFrame.decode(b) for b in sent]
    assert [k for k, f in enumerate(frames) if f.arms_away] == list(range(30, 40))  # both out of view: not one
    assert all(f.arms_unseen and f.z_g is not None and not f.decoupled for f in frames[30:40])
    assert stats.frames_arms_away == 10


class FakeSession:
    """Takes the subscriber's callback; the test calls it."""

    def declare_subscriber(self, key: str, callback):
        self.callback = callback
        return types.SimpleNamespace(undeclare=lambda: None)


def _sample(payload: bytes):
    return types.SimpleNamespace(payload=types.SimpleNamespace(to_bytes=lambda: payload))


def test_an_external_trackers_untracked_arm_is_held_then_rests_like_the_cameras():
    """A real Kinect v2 capture replayed as SkeletonFrames with its tracking states, its right arm then lost for
    2 s: held for the hold time, then at rest; seen again, followed at once; the left arm as tracked throughout."""
    from shared.data.msrc import KINECT2, read_skeleton_csv
    from shared.data.synth_gestures import rest_pose
    from shared.features import limb_vectors
    from shared.skeleton import fill_torso, map_joint_names, place_hand_tips, to_canonical
    from shared.tracking.stream import TrackingConfig
    from shared.wire import SkeletonFrame

    t_s, points, state = read_skeleton_csv(REPO / "tests" / "data" / "kinect" / "wavehand.csv")
    truth = limb_vectors(fill_torso(place_hand_tips(to_canonical(points, map_joint_names(KINECT2.joints)))))
    arm = [KINECT2.joints.index(n) for n in ("ElbowRight", "WristRight", "HandRight", "HandTipRight", "ThumbRight")]
    now = [0.0]
    session = FakeSession()
    cfg = TrackingConfig()
    source = ZenohSkeleton(session, "plbm/default/tracker/skeleton", cfg, clock=lambda: now[0])
    feats, resting = [], []
    for k in range(120):
        st = state[k].astype(np.uint8)
        joints = points[k].copy()
        if 30 <= k < 90:  # the right arm lost: the tracker says so, its positions are junk
            st[arm] = 0
            joints[arm] = np.nan
        now[0] = float(t_s[k])
        session.callback(_sample(SkeletonFrame(int(t_s[k] * 1e9), joints, KINECT2.joints, st).encode()))
        feats.append(source.read())
        resting.append(source.extras()["resting"])
    feats = np.array(feats)
    lost_s = t_s[30:90] - t_s[29]  # since the arm was last seen
    held = lost_s <= cfg.hold_s
    assert [r for r, h in zip(resting[30:90], held, strict=True) if h] == [()] * held.sum()
    assert [r for r, h in zip(resting[30:90], held, strict=True) if not h] == [("right",)] * (~held).sum()
    assert resting[:30] + resting[90:] == [()] * 60
    np.testing.assert_allclose(feats[:, :9], truth[:120, :9], atol=1e-5)  # the left arm as tracked (float32)
    np.testing.assert_allclose(feats[90:], truth[90:120], atol=1e-5)  # back at once
    settled = feats[30:90][lost_s > cfg.hold_s + cfg.arm_rest_s + 0.04, 9:].reshape(-1, 3, 3)
    np.testing.assert_allclose(settled, np.broadcast_to(rest_pose().reshape(2, 3, 3)[1], settled.shape), atol=1e-6)
    summary = source.stats()["external_tracker"]
    assert summary["frames"] == 120 and summary["untracked"] == 0 and summary["rejected"] == {}
    assert summary["held_joints"] > 0 and 0.1 < summary["arms_resting_frac"] < 0.25


def test_an_external_trackers_junk_is_counted_and_said():
    from shared.wire import SkeletonFrame

    now = [0.0]
    session = FakeSession()
    source = ZenohSkeleton(session, "plbm/default/tracker/skeleton", clock=lambda: now[0])
    now[0] = 3.5
    assert any("nothing from an external tracker on plbm/default/tracker/skeleton yet" in n for n in source.notes())
    session.callback(_sample(b"junk"))
    session.callback(_sample(SkeletonFrame(1, np.zeros((3, 3)), ("A", "B", "C")).encode()))  # no shoulders
    session.callback(_sample(SkeletonFrame(1, np.full((20, 3), 3e38)).encode()))  # lengths overflow: no frame
    assert source.read() is None
    notes = source.notes()
    assert len(notes) == 1 and "2 frames on plbm/default/tracker/skeleton rejected" in notes[0]
    assert "lacks joints the gesture features need" in notes[0]
    assert source.notes() == []  # said once, until more come
    now[0] = 5.6  # the good frame came at 3.5: the tracker stopped
    assert any("the tracker on plbm/default/tracker/skeleton sent nothing for 2 s" in n for n in source.notes())
    assert source.notes() == []
    now[0] = 9.0
    session.callback(_sample(SkeletonFrame(1, np.random.default_rng(3).normal(size=(20, 3))).encode()))
    assert source.notes() == ["the tracker on plbm/default/tracker/skeleton is back after 5.5 s"]
    s = source.stats()["external_tracker"]
    assert s["rejected"] == {"malformed": 1, "skeleton": 1} and s["frames"] == 2 and s["untracked"] == 1


def test_an_external_trackers_frame_wakes_the_loop_when_it_arrives():
    import threading

    from shared.wire import SkeletonFrame

    session = FakeSession()
    source = ZenohSkeleton(session, "plbm/default/tracker/skeleton")
    assert source.paced  # the loop waits for the tracker's frames, not a timer of its own
    source.wait(0.05)
    assert source.read() is None
    joints = np.random.default_rng(2).normal(size=(20, 3))
    timer = threading.Timer(0.2, lambda: session.callback(_sample(SkeletonFrame(1, joints).encode())))
    timer.start()
    t0 = time.monotonic()
    source.wait(10.0)
    waited = time.monotonic() - t0
    timer.join()
    assert 0.15 < waited < 5.0 and source.read() is not None and "t_ns" in source.extras()
    assert source.stats()["external_tracker"]["waited_ms"]["max"] < 1000


class SlowCamera(SkeletonSource):
    """A paced source whose images come at 8 fps (a webcam in a dim room), the operator in all but images 10-14."""

    paced = True
    rate_hz = 8.0

    def __init__(self, features: np.ndarray, images: int) -> None:
        self.features, self.images, self.taken = features, images, 0
        self._next_s = time.monotonic() + 1.0 / self.rate_hz
        self._ready = False

    def wait(self, timeout_s: float) -> bool:
        if not self._ready and self.taken < self.images:
            time.sleep(max(0.0, min(timeout_s, self._next_s - time.monotonic())))
            if time.monotonic() >= self._next_s:
                self._ready, self._next_s = True, self._next_s + 1.0 / self.rate_hz
        return self._ready

    def read(self) -> np.ndarray | None:
        if not self._ready:
            return None
        self._ready, self.taken = False, self.taken + 1
        return None if 10 <= self.taken - 1 < 15 else self.features[self.taken - 1]

    @property
    def ended(self) -> str:  # type: ignore[override]
        return "the last image" if self.taken >= self.images else ""


def test_a_camera_slower_than_the_wait_counts_only_its_images_without_a_person(monkeypatch):
    import operator_client.loop as operator_loop_module

    monkeypatch.setattr(operator_loop_module, "PACED_WAIT_S", 0.05)  # shorter than the camera's 125 ms between images
    skeleton = SlowCamera(np.random.default_rng(3).normal(size=(24, 18)), images=24)
    sent: list[bytes] = []
    stats = operator_loop(OperatorConfig(duration_s=10.0), skeleton, NoFace(), Models.load(), sent.append,
                          Decoupling([]), StopFlag(install=False), run=7, log=lambda _: None)
    assert skeleton.taken == 24 and stats.ended == "the last image"
    assert stats.frames_without_skeleton == 5  # images 10-14, not the loop's wake-ups between images
    assert stats.frames_sent == len(sent) == 19


def test_a_slower_camera_gives_the_encoder_the_styles_of_its_own_rate():
    """A webcam at 15 fps (a dim room): its 25-frame windows would span 1.7 s of motion where the encoder was trained
    on 0.83 s. The client resamples it to the encoder's 30 Hz: the styles it sends are those of the motion at 30 Hz."""
    from shared.data.load import load_clips
    from shared.timeseries import resample

    models = Models.load()
    x = load_clips([str(REPO / "tests" / "data" / "kinect" / "wavehand.csv")], fps=FRAME_HZ)[0].features()
    stream = models.gesture_encoder.stream()
    truth = np.array([stream.push(f) for f in x])  # the styles of the 30 Hz capture
    _, slow = resample(np.arange(len(x)) / FRAME_HZ, x, 15.0)
    sent: list[bytes] = []
    stop = StopFlag(install=False)

    def publish(b: bytes) -> None:
        sent.append(b)
        if len(sent) == len(slow):
            stop.set()

    operator_loop(OperatorConfig(fps=300.0, duration_s=None), LoopedSkeleton(slow, rate_hz=15.0), NoFace(), models,
                  publish, Decoupling([]), stop, run=7, log=lambda _: None)
    got = np.array([StyleFrame.decode(b).z_g for b in sent])
    k = np.arange(len(got))
    err = ((got - truth[np.minimum(2 * k, len(truth) - 1)]) ** 2).sum(axis=1)[k >= 15].mean()
    stream = models.gesture_encoder.stream()
    as_sent = np.array([stream.push(f) for f in slow])  # what the encoder made of the frames as they came, before
    err_before = ((as_sent - truth[np.minimum(2 * k, len(truth) - 1)]) ** 2).sum(axis=1)[k >= 15].mean()
    spread = truth.var(axis=0).sum()
    assert err < 0.02 * spread and err_before > 0.1 * spread  # measured: 0.3% and 21% of the styles' variance


class FaceFor(FaceSource):
    """Recorded landmarks for the first `seen` reads, then no face."""

    def __init__(self, frames: np.ndarray, seen: int) -> None:
        self.frames, self.seen, self.frame = frames, seen, 0

    def read(self) -> np.ndarray | None:
        self.frame += 1
        return self.frames[self.frame - 1] if self.frame <= self.seen else None


def test_a_face_unseen_past_the_hold_is_not_sent():
    models = Models.load()
    pb = Playback.build("identity", seed=1, sequences=1, part_s=(2.0, 2.5))
    sent: list[bytes] = []
    op = OperatorConfig(fps=100.0, duration_s=1.5, status_every_s=0.4)
    log: list[str] = []
    stats = operator_loop(op, LoopedSkeleton(pb.features), FaceFor(pb.face_operator, 30), models, sent.append,
                          Decoupling([]), StopFlag(install=False), run=7, log=log.append)
    assert any("your face not seen for" in line and "the robot gets none" in line for line in log), log
    frames = [StyleFrame.decode(b) for b in sent]
    with_face = [f.z_f is not None for f in frames]
    assert with_face[:30] == [True] * 30
    k = with_face.index(False)
    assert not any(with_face[k:])  # gone for good once the hold ran out
    held_s = (frames[k].t_ns - frames[29].t_ns) / 1e9
    assert op.face_hold_s - 0.05 < held_s < op.face_hold_s + 0.1, held_s
    assert stats.frames_without_face == len(frames) - k


def test_a_source_frame_holding_nan_is_dropped_before_it_spoils_the_encoder():
    models = Models.load()
    pb = Playback.build("identity", seed=1, sequences=1, part_s=(2.0, 2.5))
    feats = pb.features.copy()
    feats[10, 4] = np.nan
    faces = pb.face_operator.copy()
    faces[20, 3, 0] = np.inf
    sent: list[bytes] = []
    stats = operator_loop(OperatorConfig(fps=100.0, duration_s=0.6), LoopedSkeleton(feats), LoopedFace(faces), models,
                          sent.append, Decoupling([]), StopFlag(install=False), run=7, log=lambda _: None)
    frames = [StyleFrame.decode(b) for b in sent]  # every frame sent decodes: none holds a NaN
    assert stats.non_finite == 2 and len(frames) == stats.frames_sent >= 40
    assert all(f.z_f is not None for f in frames)  # the face's one bad frame is held over, not sent


def _through_the_source(frames: list[bytes]) -> np.ndarray:
    session = FakeSession()
    source = ZenohSkeleton(session, "plbm/default/tracker/skeleton")
    out = []
    for payload in frames:
        session.callback(_sample(payload))
        out.append(source.read())
    assert source.stats()["external_tracker"]["rejected"] == {}
    return np.array(out)


def test_a_mediapipe_pose_by_its_landmark_names_gives_the_trackers_arms():
    """MediaPipe's world landmarks of the committed clip, sent as they come (its 33 names, y down): the upper arms and
    forearms are those our own tracker makes of them; the hand (the index knuckle here, the knuckles' middle there)
    within 20 degrees."""
    from shared.features import limb_vectors
    from shared.skeleton import MEDIAPIPE_POSE_JOINTS
    from shared.tracking.landmarks import skeleton_from_pose
    from shared.wire import SkeletonFrame

    world = np.load(REPO / "tests" / "data" / "video" / "landmarks.npz")["pose_world"].astype(float)
    world = world[np.isfinite(world).all(axis=(1, 2))]
    assert len(world) >= 20
    got = _through_the_source([SkeletonFrame(k, w[:, :3], MEDIAPIPE_POSE_JOINTS).encode() for k, w in enumerate(world)])
    want = np.array([limb_vectors(skeleton_from_pose(w)[0][None])[0] for w in world])
    got, want = got.reshape(-1, 6, 3), want.reshape(-1, 6, 3)
    angle = np.degrees(np.arccos(np.clip((got * want).sum(axis=2), -1.0, 1.0)))
    assert angle[:, [0, 1, 3, 4]].max() < 0.01 and angle[:, [2, 5]].max() < 20.0


def test_an_azure_kinect_skeleton_in_millimetres_and_y_down_gives_the_kinect_v2_arms():
    """The Kinect v2 capture re-expressed as the Azure Kinect's SDK gives a body (its 32 names and order, mm, the
    camera's y down, confidence 0-3): the same features as the capture read as it is."""
    from shared.data.msrc import KINECT2, read_skeleton_csv
    from shared.features import limb_vectors
    from shared.skeleton import AZURE_KINECT_JOINTS, fill_torso, map_joint_names, place_hand_tips, to_canonical
    from shared.wire import SkeletonFrame

    _, points, _ = read_skeleton_csv(REPO / "tests" / "data" / "kinect" / "drawlines.csv")
    points = points[:60]
    want = limb_vectors(fill_torso(place_hand_tips(to_canonical(points, map_joint_names(KINECT2.joints)))))
    v2 = {n.lower(): k for k, n in enumerate(KINECT2.joints)}
    same = {"PELVIS": "spinebase", "SPINE_NAVEL": "spinemid", "SPINE_CHEST": "spinemid", "NECK": "spineshoulder",
            "CLAVICLE_LEFT": "spineshoulder", "CLAVICLE_RIGHT": "spineshoulder", "NOSE": "head", "EYE_LEFT": "head",
            "EAR_LEFT": "head", "EYE_RIGHT": "head", "EAR_RIGHT": "head"}
    order = [v2[same.get(n, n.replace("_", "").lower())] for n in AZURE_KINECT_JOINTS]
    azure = points[:, order] * np.array([-1000.0, -1000.0, 1000.0])  # mm, rotated half a turn about the view axis
    confidence = np.full(len(AZURE_KINECT_JOINTS), 3, np.uint8)
    got = _through_the_source([SkeletonFrame(k, a, AZURE_KINECT_JOINTS, confidence).encode()
                               for k, a in enumerate(azure)])
    np.testing.assert_allclose(got, want, atol=1e-5)
