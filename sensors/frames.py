"""Images in real time from a camera or a video, for the trackers of both processes (the operator's skeleton and
face, the robot camera's audience): capture on a thread of its own, the newest image kept, a camera that stops opened
again."""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import ConfigError, require_positive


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
        """Begin capturing (once: a second call does nothing)."""
        if self._thread.ident is None:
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

    def images(self, stop: threading.Event, poll_s: float = 0.2) -> Iterator[tuple[np.ndarray, int]]:
        """Each newest image and its capture time [ns] as it comes, until `stop` is set or the images end."""
        while not stop.is_set():
            got = self.take(poll_s)
            if got is not None:
                yield got
            elif self.ended:
                return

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

    def __init__(self, index: int, fail_s: float, width: int, mirrored: bool = False, retry_s: float = 1.0,
                 flag: str = "--skeleton") -> None:
        super().__init__(width, mirrored)
        cv2 = _cv2()
        self.index = index
        with _opencv_quiet(cv2):  # a camera that is not there: our one line, not OpenCV's two warnings
            self.cap = cv2.VideoCapture(index)
        if not self.cap.isOpened():
            raise ConfigError(f"camera {index} could not be opened (is it connected, and not used by another program? "
                              f"`ls /dev/video*` lists cameras; pick one with {flag} camera:INDEX)")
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
        with _opencv_quiet(cv2):  # a file that is no video: our one line, not OpenCV's warning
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


def open_frames(spec: str, width: int, loop: bool, mirrored: bool = False, fail_s: float = 2.0, retry_s: float = 1.0,
                flag: str = "--skeleton", start: bool = True) -> Frames:
    """`camera[:INDEX]` or `video:PATH` as frames, `width` pixels wide, started unless `start` is False (a video then
    waits for its reader: its first images are not played to no one); `flag` names the option in errors."""
    require_positive("--tracker.camera-fail-s", fail_s)
    require_positive("--tracker.camera-retry-s", retry_s)
    if not 64 <= width <= 4096:
        raise ConfigError(f"--tracker.width {width}: the tracked image's width must be 64-4096 pixels (640 is "
                          "what the models were measured at)")
    kind, _, arg = spec.partition(":")
    if kind == "camera":
        try:
            index = int(arg or 0)
        except ValueError:
            raise ConfigError(f"{flag} {spec!r}: camera:INDEX takes a number, e.g. camera:0") from None
        frames: Frames = CameraFrames(index, fail_s, width, mirrored, retry_s, flag)
    elif kind == "video":
        if not arg:
            raise ConfigError(f"{flag} video:PATH needs the video's path")
        frames = VideoFrames(arg, loop, width, mirrored)
    else:
        raise ConfigError(f"{spec!r} is not a camera or video source")
    if start:
        frames.start()
    return frames
