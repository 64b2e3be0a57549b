"""The operator in front of a camera (or in a video played in real time): capture on one thread, MediaPipe and the
landmark mapping on another, the newest tracked frame kept for the operator loop, and an optional preview video."""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import ConfigError, require_positive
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


def _cv2() -> Any:
    import cv2

    return cv2


@contextmanager
def _opencv_quiet(cv2: Any) -> Iterator[None]:
    """OpenCV's own log at errors only, for the block."""
    log = getattr(getattr(cv2, "utils", None), "logging", None)
    before = None if log is None else log.getLogLevel()
    if log is not None:
        log.setLogLevel(log.LOG_LEVEL_ERROR)
    try:
        yield
    finally:
        if log is not None:
            log.setLogLevel(before)


class Frames(ABC):
    """Images with their capture times, the newest kept (older ones are dropped: the tracker takes the present)."""

    fps = 30.0  # the images' rate [Hz]
    name = "images"

    def __init__(self, width: int, mirrored: bool = False) -> None:
        self.width = width
        self.mirrored = mirrored  # flip each image left to right (`TrackerConfig.mirrored`)
        self._cond = threading.Condition()
        self._frame: np.ndarray | None = None
        self._capture_ns = 0
        self.ended = ""  # why no more images come ("" while they do)
        self.captured = 0
        self.dropped = 0  # images replaced before the tracker took them
        self.failures = 0  # times the source stopped giving images and was opened again
        self.down_s = 0.0  # how long it gave none, in all [s]
        self._notes: deque[str] = deque(maxlen=16)  # what the operator is told as it happens
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._guarded, name="capture", daemon=True)

    def start(self) -> None:
        """Begin capturing."""
        self._thread.start()

    def _guarded(self) -> None:
        try:
            self._run()
        except Exception as exc:  # the capture thread's edge: the images end with a reason the client reports
            self._end(f"{self.name} failed: {type(exc).__name__}: {exc}")

    def _put(self, frame: np.ndarray, capture_ns: int) -> None:
        h, w = frame.shape[:2]  # scaled and flipped here, on the capture thread, so the tracker's time is the tracker's
        if w != self.width:
            cv2 = _cv2()
            frame = cv2.resize(frame, (self.width, round(h * self.width / w)), interpolation=cv2.INTER_AREA)
        if self.mirrored:
            frame = np.ascontiguousarray(frame[:, ::-1])
        with self._cond:
            self.dropped += int(self._frame is not None)
            self._frame, self._capture_ns = frame, capture_ns
            self.captured += 1
            self._cond.notify_all()

    def note(self, line: str) -> None:
        """Something the operator is told now (the capture thread's news: a camera lost, a camera back)."""
        self._notes.append(line)

    def notes(self) -> list[str]:
        """The news since the last call."""
        out = []
        while self._notes:
            out.append(self._notes.popleft())
        return out

    def _end(self, why: str) -> None:
        with self._cond:
            self.ended = why
            self._cond.notify_all()

    def take(self, timeout_s: float) -> tuple[np.ndarray, int] | None:
        """The newest image and its capture time [ns], once; None if none came within `timeout_s` or they ended."""
        with self._cond:
            self._cond.wait_for(lambda: self._frame is not None or bool(self.ended), timeout_s)
            if self._frame is None:
                return None
            out = (self._frame, self._capture_ns)
            self._frame = None
            return out

    @abstractmethod
    def _run(self) -> None:
        """The capture thread."""

    def close(self) -> None:
        """Stop capturing."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)


class CameraFrames(Frames):
    """A camera through OpenCV (`camera:INDEX`, e.g. /dev/video0 is 0)."""

    def __init__(self, index: int, fail_s: float, width: int, mirrored: bool = False, retry_s: float = 1.0) -> None:
        super().__init__(width, mirrored)
        cv2 = _cv2()
        self.index = index
        self.cap = cv2.VideoCapture(index)
        if not self.cap.isOpened():
            raise ConfigError(f"camera {index} could not be opened (is it connected, and not used by another program? "
                              "`ls /dev/video*` lists cameras; pick one with --skeleton camera:INDEX)")
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 30.0)
        self.name = f"camera {index}"
        self.fail_s, self.retry_s = fail_s, retry_s

    def _run(self) -> None:
        last_ok = time.monotonic()
        while not self._stop.is_set():
            why = ""
            try:
                ok, frame = self.cap.read()
            except Exception as exc:  # a driver that raises (a device gone mid-read) is a camera that stopped
                ok, frame, why = False, None, f"failed ({type(exc).__name__}: {exc})"
            now = time.monotonic()
            if ok and frame is not None:
                last_ok = now
                self._put(frame, time.time_ns())
            elif why or now - last_ok > self.fail_s:
                self._reopen(why or f"gave no image for {self.fail_s:g} s (unplugged?)", last_ok)
                last_ok = time.monotonic()
            else:
                time.sleep(0.01)
        self._release(self.cap)

    def _reopen(self, why: str, last_ok: float) -> None:
        """The camera stopped: say so, then open it again every `retry_s` until it gives an image (or the client
        stops). No frames go out meanwhile, so the robot's watchdog holds, recalls and rests as for a lost link."""
        self.failures += 1
        self.note(f"{self.name} {why}; opening it again every {self.retry_s:g} s")
        self._release(self.cap)
        cv2 = _cv2()
        while not self._stop.wait(self.retry_s):
            try:
                with _opencv_quiet(cv2):  # not OpenCV's two warnings a second while the camera is away
                    cap = cv2.VideoCapture(self.index)
                    ok, frame = cap.read() if cap.isOpened() else (False, None)
            except Exception:  # still gone
                continue
            if ok and frame is not None:
                self.cap = cap
                gone_s = time.monotonic() - last_ok
                self.down_s += gone_s
                self.note(f"{self.name} is back after {gone_s:.1f} s without images")
                self._put(frame, time.time_ns())
                return
            self._release(cap)

    @staticmethod
    def _release(cap: Any) -> None:
        try:
            cap.release()
        except Exception:  # a device already gone: nothing left to free
            pass


class VideoFrames(Frames):
    """A video file played in real time at its own rate, as a camera would give it (`video:PATH`)."""

    def __init__(self, path: str, loop: bool, width: int, mirrored: bool = False) -> None:
        super().__init__(width, mirrored)
        cv2 = _cv2()
        if not Path(path).is_file():
            raise ConfigError(f"video {path!r}: " + ("a folder, not a video file" if Path(path).is_dir()
                                                     else "no such file"))
        # one decoding thread: a 1080p H.264 stream costs a core's half either way, and the tracker needs the rest
        self.cap = cv2.VideoCapture(path, cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
        ok, first = self.cap.read() if self.cap.isOpened() else (False, None)
        if not ok or first is None:
            raise ConfigError(f"video {path!r}: OpenCV cannot read it (a video in mp4, avi, mov or mkv that FFmpeg "
                              "decodes?)")
        self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS) or 30.0)
        self.name = f"video {Path(path).name}"
        self.loop = loop

    def _run(self) -> None:
        cv2 = _cv2()
        period_s = 1.0 / self.fps
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            ok, frame = self.cap.read()
            if not ok or frame is None:
                if not self.loop:
                    self._end(f"{self.name} ended after {self.captured} frames")
                    break
                self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                continue
            delay = t0 + k * period_s - time.monotonic()  # a frame is captured at its time, not before
            if delay > 0 and self._stop.wait(delay):
                break
            self._put(frame, time.time_ns())
            k += 1
        self.cap.release()


def open_frames(spec: str, cfg: TrackerConfig, loop: bool) -> Frames:
    """`camera[:INDEX]` or `video:PATH` as started frames."""
    require_positive("--tracker.camera-fail-s", cfg.camera_fail_s)
    require_positive("--tracker.camera-retry-s", cfg.camera_retry_s)
    if not 64 <= cfg.width <= 4096:
        raise ConfigError(f"--tracker.width {cfg.width}: the tracked image's width must be 64-4096 pixels (640 is "
                          "what the models were measured at)")
    kind, _, arg = spec.partition(":")
    if kind == "camera":
        try:
            index = int(arg or 0)
        except ValueError:
            raise ConfigError(f"--skeleton {spec!r}: camera:INDEX takes a number, e.g. camera:0") from None
        frames: Frames = CameraFrames(index, cfg.camera_fail_s, cfg.width, cfg.mirrored, cfg.camera_retry_s)
    elif kind == "video":
        if not arg:
            raise ConfigError("--skeleton video:PATH needs the video's path")
        frames = VideoFrames(arg, loop, cfg.width, cfg.mirrored)
    else:
        raise ConfigError(f"{spec!r} is not a camera or video source")
    frames.start()
    return frames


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
            while not self._stop.is_set():
                got = self.frames.take(0.2)
                if got is None:
                    if self.frames.ended:
                        break
                    continue
                image, capture_ns = got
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
                "pitch_neutral_rad": round(self.mapper.pitch_neutral_rad, 4), "track_ms": pct(self.track_ms),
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
