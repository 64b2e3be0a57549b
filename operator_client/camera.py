"""The operator in front of a camera (or in a video played in real time): capture on one thread, MediaPipe and the
landmark mapping on another, the newest tracked frame kept for the operator loop, and an optional preview video."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sensors import frames as sensor_frames
from sensors.frames import Frames, _cv2
from shared.metrics import Window
from shared.tracking.holistic import Backend, TrackerModel, open_backend
from shared.tracking.landmarks import POSE_JOINTS
from shared.tracking.stream import SkeletonTracker, Tracked, TrackingConfig


@dataclass(frozen=True)
class TrackerConfig:
    """The camera tracker: the image it sees, the models, the landmark mapping."""

    width: int = 640  # images are scaled to this width before tracking [pixels] (MediaPipe's models crop anyway)
    models: TrackerModel = field(default_factory=TrackerModel)
    mapping: TrackingConfig = field(default_factory=TrackingConfig)
    camera_fail_s: float = 2.0  # a camera that gives no frame for this long has failed: it is opened again
    camera_retry_s: float = 1.0  # ... this often, until it gives images again (the client keeps running meanwhile)
    mirrored: bool = False  # the camera's images are mirrored (a selfie view): flip them back before tracking
    # Some webcams and phone-camera apps send a mirror image (your right hand on the image's right); flipped back, the
    # robot's right arm follows your right. Without it such a camera swaps the robot's arms


def open_frames(spec: str, cfg: TrackerConfig, loop: bool, start: bool = True) -> Frames:
    """`camera[:INDEX]` or `video:PATH` as frames, as the tracker's config says (`sensors.frames`); started, or with
    `start` False left for a `LiveTracker` to start once its models are loaded."""
    return sensor_frames.open_frames(spec, cfg.width, loop, cfg.mirrored, cfg.camera_fail_s, cfg.camera_retry_s,
                                     start=start)


@dataclass
class TrackedFrame:
    """A tracked image: what was found, and when each stage ended (wall clock, ns)."""

    tracked: Tracked | None
    capture_ns: int
    track_start_ns: int
    tracked_ns: int
    index: int  # 1 for the first image tracked, +1 per image


class LiveTracker:
    """Frames -> MediaPipe -> `SkeletonTracker`, on its own thread; readers take the newest result by count."""

    def __init__(self, frames: Frames, cfg: TrackerConfig, preview: Path | None = None,
                 backend: Backend | None = None, view: Any = None) -> None:
        self.frames = frames
        self.cfg = cfg
        self.backend = backend if backend is not None else open_backend(cfg.models)
        frames.start()  # unless started already: the images come once the models are loaded
        self.mapper = SkeletonTracker(cfg.mapping)
        self.preview = Preview(preview, frames.fps) if preview is not None else None
        self.view = view  # the live page (`operator_client.view.OperatorView`), or None
        self.track_ms = Window()
        self.queue_ms = Window()  # capture -> the tracker took the image
        self._cond = threading.Condition()
        self.newest: TrackedFrame | None = None
        self.count = 0
        self.error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tracker", daemon=True)
        self._thread.start()

    @property
    def ended(self) -> str:
        """Why no more frames come ("" while they do)."""
        return self.error or (self.frames.ended if self._thread_done() else "")

    def _thread_done(self) -> bool:
        return not self._thread.is_alive()

    def _run(self) -> None:
        cv2 = _cv2()
        try:
            for image, capture_ns in self.frames.images(self._stop):
                start_ns = time.time_ns()
                landmarks = self.backend.process(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
                tracked = self.mapper(landmarks, capture_ns / 1e9)
                done_ns = time.time_ns()
                self.queue_ms.add((start_ns - capture_ns) / 1e6)
                self.track_ms.add((done_ns - start_ns) / 1e6)
                with self._cond:
                    self.count += 1
                    self.newest = TrackedFrame(tracked, capture_ns, start_ns, done_ns, self.count)
                    self._cond.notify_all()
                if self.preview is not None:  # after the result is out: drawing never delays a frame
                    self.preview.write(image, landmarks, tracked)
                if self.view is not None:
                    self.view.frame(self.count, image, landmarks, tracked, (done_ns - start_ns) / 1e6)
        except Exception as exc:  # the tracker thread's edge: the operator loop reports it and exits cleanly
            self.error = f"the tracker failed: {type(exc).__name__}: {exc}"
        finally:
            with self._cond:
                self._cond.notify_all()

    def wait_newer(self, count: int, timeout_s: float) -> TrackedFrame | None:
        """The newest result once it is newer than `count`, waiting up to `timeout_s`; None otherwise."""
        with self._cond:
            self._cond.wait_for(lambda: self.count > count or self._thread_done(), timeout_s)
            return self.newest if self.count > count else None

    def stats(self) -> dict[str, Any]:
        """The tracker's figures for the exit summary."""
        def pct(w: Window) -> dict[str, float]:
            v = w.values() if len(w) else np.zeros(1)
            return {"p50": round(float(np.percentile(v, 50)), 2), "p99": round(float(np.percentile(v, 99)), 2),
                    "max": round(float(v.max()), 2)}

        return {"source": self.frames.name, "model": self.cfg.models.model, "images": self.frames.captured,
                "images_dropped": self.frames.dropped, "source_failures": self.frames.failures,
                "source_down_s": round(self.frames.down_s, 2), **self.mapper.stats.as_dict(),
                "glitches": self.mapper.hold.glitches, "pitch_neutral_rad": round(self.mapper.pitch_neutral_rad, 4),
                "track_ms": pct(self.track_ms),
                "queue_ms": pct(self.queue_ms), "ended": self.ended}

    def close(self) -> None:
        """Stop the threads, free the models, finish the preview."""
        self._stop.set()
        self.frames.close()
        self._thread.join(10.0)
        self.backend.close()
        if self.preview is not None:
            self.preview.close()


BONES = (("ShoulderLeft", "ElbowLeft"), ("ElbowLeft", "WristLeft"), ("ShoulderRight", "ElbowRight"),
         ("ElbowRight", "WristRight"), ("ShoulderLeft", "ShoulderRight"), ("ShoulderLeft", "HipLeft"),
         ("ShoulderRight", "HipRight"), ("HipLeft", "HipRight"))  # what the preview and the live page draw


class Preview:
    """What the operator sees: the tracked images with the skeleton, the face points and the head's angles drawn."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.fps = fps
        self.writer: Any = None
        self.frames = 0

    def write(self, image: np.ndarray, landmarks: Any, tracked: Tracked | None) -> None:
        """Draw over one image (BGR) and append it."""
        cv2 = _cv2()
        canvas = image.copy()
        h, w = canvas.shape[:2]
        pose = landmarks.pose_image
        if pose is not None:
            pts = {name: (int(pose[i, 0] * w), int(pose[i, 1] * h)) for name, i in POSE_JOINTS.items()}
            for a, b in BONES:
                color = (80, 220, 80) if "Left" in a or "Left" in b else (60, 140, 255)
                cv2.line(canvas, pts[a], pts[b], color, 3, cv2.LINE_AA)
            for p in pts.values():
                cv2.circle(canvas, p, 4, (255, 255, 255), -1, cv2.LINE_AA)
        if tracked is not None and tracked.face is not None:
            for x, y in tracked.face:
                cv2.circle(canvas, (int(x), int(y)), 1, (0, 255, 255), -1)
        label = "no person" if tracked is None else ("tracked" if tracked.features is not None else "untracked")
        if tracked is not None and tracked.resting:
            label += f" ({' and '.join(tracked.resting)} arm out of view: at rest)"
        if tracked is not None and tracked.head is not None:
            label += f"  head yaw {np.degrees(tracked.head[0]):+.0f} pitch {np.degrees(tracked.head[1]):+.0f} deg"
        cv2.putText(canvas, label, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
        if self.writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
        self.writer.write(canvas)
        self.frames += 1

    def close(self) -> None:
        """Finish the file."""
        if self.writer is not None:
            self.writer.release()
