"""A video file as one more skeleton source: every frame tracked (no real-time pacing, none dropped), the person's
skeleton as a `Clip`, with how much of it was tracked. `plbm-data inspect VIDEO` and `convert VIDEO` read it here."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.data.clip import Clip
from shared.errors import DataError
from shared.skeleton import JOINTS, JointMapping
from shared.timeseries import fill_gaps, resample
from shared.tracking.holistic import TrackerModel, open_backend
from shared.tracking.stream import SkeletonTracker, TrackingConfig

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def read_video(path: str | Path, width: int = 640) -> tuple[list[np.ndarray], float]:
    """Every frame of a video (BGR, scaled to `width`) and its rate [Hz]; `DataError` if it cannot be decoded."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) if cap.isOpened() else 0.0
    frames: list[np.ndarray] = []
    try:
        while True:
            ok, frame = cap.read()
            if not ok or frame is None:
                break
            h, w = frame.shape[:2]
            frames.append(cv2.resize(frame, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)
                          if w != width else frame)
    finally:
        cap.release()
    if not frames:
        raise DataError("OpenCV decodes no frame of this video (mp4, avi, mov or mkv that FFmpeg reads?)", path)
    return frames, fps if fps > 0 else 30.0


def track_video(path: str | Path, fps: float | None = None, model: TrackerModel | None = None,
                mapping: TrackingConfig | None = None, width: int = 640) -> Clip:
    """The person in a video as a clip at `fps` (the video's own rate when None).

    Untracked frames (no person, or a shoulder unseen for longer than the hold; an arm unseen so long is put at
    rest) are bridged by linear interpolation in the clip; `meta["tracked_frac"]` says how many were tracked,
    `meta["face_frac"]` how many had the face, `meta["glitches"]` how many arm joints the glitch gate did not believe,
    and `meta["head_rad"]` holds the head's yaw and pitch per frame (NaN where unknown).
    """
    import cv2

    model = model or TrackerModel()
    images, video_fps = read_video(path, width)
    backend = open_backend(model)
    tracker = SkeletonTracker(mapping or TrackingConfig())
    joints = np.full((len(images), len(JOINTS), 3), np.nan)
    head = np.full((len(images), 2), np.nan)
    tracked = np.zeros(len(images), dtype=bool)
    faces = 0
    try:
        for k, image in enumerate(images):
            t = tracker(backend.process(cv2.cvtColor(image, cv2.COLOR_BGR2RGB)), k / video_fps)
            if t is None:
                continue
            faces += int(t.face is not None)
            if t.head is not None:
                head[k] = t.head
            if t.features is not None:
                joints[k], tracked[k] = t.joints, True
    finally:
        backend.close()
    if not tracked.any():
        raise DataError(f"no person was tracked in any of the {len(images)} frames", path)
    frac = float(tracked.mean())
    joints[~tracked] = np.nan
    joints = fill_gaps(joints)
    rate = fps or video_fps
    if abs(rate - video_fps) > 1e-6:
        _, joints = resample(np.arange(len(joints)) / video_fps, joints, rate)
        _, head = resample(np.arange(len(head)) / video_fps, fill_gaps(head), rate)
    mapping_ = JointMapping("mediapipe", {name: i for i, name in enumerate(JOINTS)})
    return Clip(Path(path).stem, joints, rate, "video", mapping_,
                meta={"tracked_frac": round(frac, 4), "face_frac": round(faces / len(images), 4),
                      "head_rad": head, "video_fps": video_fps, "video_frames": len(images),
                      "tracker_model": model.model,
                      "glitches": tracker.hold.glitches})
