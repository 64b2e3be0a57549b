"""The camera path without a camera or MediaPipe: a fake capture that fails, a fake tracker backend, the real
operator loop. The recorded landmarks (tests/data/video/landmarks.npz) stand in for MediaPipe's output."""

from __future__ import annotations

import types

import numpy as np

import operator_client.camera as camera
from operator_client.camera import LiveTracker, TrackerConfig
from operator_client.main import Decoupling, OperatorConfig, face_spec, operator_loop
from operator_client.sources import TrackedFace, TrackedSkeleton
from shared.models.bundle import Models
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


def test_a_camera_that_stops_ends_the_client_with_a_message_and_its_frames_sent(monkeypatch):
    import cv2

    fake_cv2 = types.SimpleNamespace(VideoCapture=FakeCapture, CAP_PROP_FPS=cv2.CAP_PROP_FPS, resize=cv2.resize,
                                     INTER_AREA=cv2.INTER_AREA, cvtColor=cv2.cvtColor, COLOR_BGR2RGB=cv2.COLOR_BGR2RGB)
    monkeypatch.setattr(camera, "_cv2", lambda: fake_cv2)
    cfg = TrackerConfig(camera_fail_s=0.3)
    frames = camera.CameraFrames(0, cfg.camera_fail_s, cfg.width)
    frames.start()
    tracker = LiveTracker(frames, cfg, backend=RecordedBackend())
    skeleton, face = TrackedSkeleton(tracker), TrackedFace(tracker, owned=False)
    sent: list[bytes] = []
    log: list[str] = []
    op = OperatorConfig(skeleton="camera", duration_s=20.0)
    try:
        stats = operator_loop(op, skeleton, face, Models.load(), sent.append, Decoupling([]), StopFlag(install=False),
                              run=7, log=log.append)
    finally:
        skeleton.close()
    assert "camera 0 gave no image for 0.3 s" in stats.ended
    assert any("camera 0 gave no image" in line and "exiting" in line for line in log)
    assert 30 <= stats.frames_sent <= 40  # one frame per tracked image, as they come
    frames_out = [StyleFrame.decode(b) for b in sent]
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


def test_a_camera_driver_that_raises_ends_the_images_with_its_reason(monkeypatch):
    import cv2

    fake_cv2 = types.SimpleNamespace(VideoCapture=BrokenCapture, CAP_PROP_FPS=cv2.CAP_PROP_FPS, resize=cv2.resize,
                                     INTER_AREA=cv2.INTER_AREA)
    monkeypatch.setattr(camera, "_cv2", lambda: fake_cv2)
    frames = camera.CameraFrames(0, 1.0, 640)
    frames.start()
    while frames.take(1.0) is not None:
        pass
    frames.close()
    assert frames.ended == "camera 0 failed: OSError: device disappeared"


def test_a_bad_tracker_width_is_refused():
    import pytest

    from shared.errors import ConfigError

    with pytest.raises(ConfigError, match="must be 64-4096 pixels"):
        camera.open_frames("camera:0", TrackerConfig(width=0), loop=False)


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
    from operator_client.main import OperatorStats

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
        frames = camera.open_frames(f"video:{path}", TrackerConfig(width=64, mirrored=mirrored), loop=False)
        try:
            got = frames.take(5.0)
        finally:
            frames.close()
        assert got is not None
        seen = got[0].mean(axis=(0, 2))  # (64,) brightness across the tracked image, scaled to its width
        assert seen.shape == (64,) and (seen[:8].mean() > seen[-8:].mean() + 100) == bright_left
