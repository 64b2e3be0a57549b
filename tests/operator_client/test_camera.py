"""The real tracker (MediaPipe, offline models) on a real person: the committed 5-second clip (tests/data/video)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from operator_client.camera import LiveTracker, TrackerConfig, open_frames
from shared.data.cli import main as data_main
from shared.data.load import load_clips
from shared.errors import ConfigError
from shared.tracking.holistic import TrackerModel, open_backend
from tests.conftest import REPO

pytest.importorskip("mediapipe")
CLIP = REPO / "tests" / "data" / "video" / "singer_seated_640x360.mp4"


def _drain(tracker: LiveTracker, timeout_s: float = 60.0) -> list:
    out, count = [], 0
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = tracker.wait_newer(count, 0.5)
        if got is not None:
            count = got.index
            out.append(got)
        elif tracker.ended:
            break
    return out


def test_a_video_is_tracked_in_real_time_and_ends_with_a_message(tmp_path):
    cfg = TrackerConfig()
    preview = tmp_path / "preview.mp4"
    tracker = LiveTracker(open_frames(f"video:{CLIP}", cfg, loop=False), cfg, preview)
    try:
        results = _drain(tracker)
    finally:
        tracker.close()
    stats = tracker.stats()
    assert "ended after 125 frames" in tracker.ended
    assert stats["images"] == 125 and len(results) == stats["frames"]
    assert stats["tracked_frac"] >= 0.9 and stats["face_frac"] >= 0.9
    tracked = [r.tracked for r in results if r.tracked is not None and r.tracked.features is not None]
    assert all(np.isfinite(t.features).all() and t.face.shape == (68, 2) for t in tracked if t.face is not None)
    assert all(r.capture_ns <= r.track_start_ns <= r.tracked_ns for r in results)
    heads = np.array([t.head for t in tracked if t.head is not None])
    assert len(heads) >= 0.9 * len(tracked) and np.abs(heads).max() < 0.8  # she faces the camera
    import cv2

    cap = cv2.VideoCapture(str(preview))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(results)
    cap.release()


def test_plbm_data_reads_a_video_as_a_skeleton_source(tmp_path, capsys):
    assert data_main(["inspect", str(CLIP), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["format"] == "video" and report["frames"] == 125 and report["fps"] == 25.0
    assert report["tracked_frac"] >= 0.9
    limbs = report["limb_lengths_m"]
    assert all(0.2 < limbs[k] < 0.4 for k in ("upper_arm_l", "upper_arm_r"))  # an adult's
    assert all(0.18 < limbs[k] < 0.35 for k in ("forearm_l", "forearm_r"))
    out = tmp_path / "singer.npz"
    assert data_main(["convert", str(CLIP), "--out", str(out)]) == 0
    (clip,) = load_clips([out])
    assert clip.fps == 30.0 and clip.frames == 149 and np.isfinite(clip.features()).all()


def test_one_person_is_kept_with_two_in_view(tmp_path):
    """Two people side by side (the clip beside itself, the right one a second later): the tracker stays on one."""
    import cv2

    from shared.tracking.stream import SkeletonTracker
    from shared.tracking.video import read_video

    images, fps = read_video(CLIP, width=320)
    backend = open_backend(TrackerModel())
    tracker = SkeletonTracker()
    hips = []
    try:
        for k in range(0, 100):
            pair = np.concatenate([images[k], images[(k + 25) % len(images)]], axis=1)  # (180, 640, 3)
            lm = backend.process(cv2.cvtColor(pair, cv2.COLOR_BGR2RGB))
            if tracker(lm, k / fps) is not None and lm.pose_image is not None:
                hips.append(float(lm.pose_image[[23, 24], 0].mean()))
    finally:
        backend.close()
    hips_a = np.array(hips)
    assert len(hips_a) >= 80
    assert (hips_a < 0.5).all() or (hips_a > 0.5).all()  # never the other half


def test_bad_tracker_settings_and_sources_say_why():
    with pytest.raises(ConfigError, match="only 1 is offline"):
        open_backend(TrackerModel(model_complexity=2))
    with pytest.raises(ConfigError, match="could not be opened"):
        open_frames("camera:97", TrackerConfig(), loop=False)
    with pytest.raises(ConfigError, match="camera:INDEX takes a number"):
        open_frames("camera:front", TrackerConfig(), loop=False)
    with pytest.raises(ConfigError, match="no such file"):
        open_frames("video:/nonexistent/clip.mp4", TrackerConfig(), loop=False)


def test_a_file_that_is_no_video_is_refused(tmp_path):
    fake = tmp_path / "notes.mp4"
    fake.write_text("not a video")
    with pytest.raises(ConfigError, match="cannot read it"):
        open_frames(f"video:{fake}", TrackerConfig(), loop=False)


def test_the_tracker_holds_on_images_another_camera_would_give(tmp_path):
    """The clip at a quarter of its pixels and darkened to a third: the same person, the same limb directions."""
    import cv2

    from shared.tracking.video import read_video, track_video

    images, fps = read_video(CLIP, 640)
    reference = track_video(CLIP).features().reshape(-1, 6, 3)
    variants = {"small": [cv2.resize(f, (320, 180), interpolation=cv2.INTER_AREA) for f in images],
                "dark": [(f * 0.35).astype(np.uint8) for f in images]}
    for name, frames in variants.items():
        path = tmp_path / f"{name}.avi"
        h, w = frames[0].shape[:2]
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
        for f in frames:
            writer.write(f)
        writer.release()
        clip = track_video(path, width=w)
        feats = clip.features().reshape(-1, 6, 3)
        n = min(len(feats), len(reference))
        angle = np.degrees(np.arccos(np.clip((feats[:n] * reference[:n]).sum(axis=2), -1.0, 1.0)))
        assert clip.meta["tracked_frac"] >= 0.9 and clip.meta["face_frac"] >= 0.9, name
        assert np.median(angle) < 10.0, f"{name}: limb directions a median {np.median(angle):.1f} deg off"


def test_a_desk_webcams_head_and_shoulders_are_tracked_with_the_arms_at_rest(tmp_path):
    """The clip cropped to what a webcam on a monitor sees (her head and shoulders, her arms below the picture): every
    image is tracked (before, none was), the arms at the rest pose, the head's angles those of the whole picture."""
    import cv2

    from shared.data.synth_gestures import rest_pose
    from shared.tracking.video import read_video, track_video

    images, fps = read_video(CLIP, 640)
    h = int(0.6 * images[0].shape[0])
    x0 = (images[0].shape[1] - h * 16 // 9) // 2
    path = tmp_path / "desk.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (640, 360))
    for f in images:
        writer.write(cv2.resize(f[:h, x0 : x0 + h * 16 // 9], (640, 360), interpolation=cv2.INTER_AREA))
    writer.release()
    clip = track_video(path)
    assert clip.meta["tracked_frac"] >= 0.9 and clip.meta["face_frac"] >= 0.9
    feats = clip.features().reshape(-1, 6, 3)
    settled = feats[int(fps) :]  # past the first hold and glide
    rest = rest_pose().reshape(6, 3)
    angle = np.degrees(np.arccos(np.clip((settled * rest).sum(axis=2), -1.0, 1.0)))
    assert np.median(angle) < 5.0, f"the arms a median {np.median(angle):.1f} deg off the rest pose"
    whole = track_video(CLIP).meta["head_rad"]
    n = min(len(whole), len(clip.meta["head_rad"]))
    off = np.degrees(np.abs(clip.meta["head_rad"][:n] - whole[:n]))
    assert np.nanmedian(off) < 5.0, f"the head's angles a median {np.nanmedian(off):.1f} deg off the whole picture's"
