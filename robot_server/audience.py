"""The robot camera's view of the audience: face features (136,) per tick, from a registry of sources: the synthetic
scenario's, an OpenFace CSV, a camera or a video (MediaPipe's Face Mesh), or none."""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from shared.data.openface import load_openface
from shared.data.playback import Playback
from shared.errors import ConfigError
from shared.face_features import face_features
from shared.metrics import Window
from shared.models.encoder import FRAME_HZ
from shared.timeseries import StreamResampler
from shared.tracking.landmarks import face_68


class AudienceSource(ABC):
    """Face features of the audience for the operator's current scenario frame (or None)."""

    @abstractmethod
    def read(self, operator_frame: int) -> np.ndarray | None:
        """Features (136,) now."""

    def notes(self) -> list[str]:
        """News for the robot's log since the last call (a camera lost, a camera back)."""
        return []

    def stats(self) -> dict[str, Any]:
        """The source's figures for the exit summary."""
        return {}

    def close(self) -> None:  # noqa: B027 (most sources hold nothing)
        """Release what the source holds."""


class AudienceStyle:
    """The audience's face style: the face a tick in (features, or None when no face is seen), the face encoder's
    style out, the faces resampled to the encoder's 30 Hz first whatever the tick's rate (at `--tick-hz 60` the
    encoder would otherwise see the face twice as fast as it was trained on)."""

    def __init__(self, stream: Any, tick_hz: float) -> None:
        self.stream, self.tick_hz = stream, tick_hz
        self.grid = StreamResampler(FRAME_HZ)
        self.style: np.ndarray | None = None

    def __call__(self, tick: int, features: np.ndarray | None) -> np.ndarray | None:
        if features is None:
            return None
        for point in self.grid.push(tick / self.tick_hz, features):
            self.style = self.stream.push(point)
        return self.style


class PlaybackAudience(AudienceSource):
    """The synthetic scenario's audience, aligned to the operator's frame so both channels co-occur."""

    def __init__(self, playback: Playback) -> None:
        self.features = face_features(playback.face_audience)
        self.playback = playback

    def read(self, operator_frame: int) -> np.ndarray:
        """The audience at the operator's frame."""
        return self.features[self.playback.index(operator_frame)]


class FileAudience(AudienceSource):
    """An OpenFace CSV of the audience, one row per tick, looped."""

    def __init__(self, path: str, fps: float) -> None:
        self.features = face_features(load_openface(path, fps=fps).landmarks)
        self.tick = 0

    def read(self, operator_frame: int) -> np.ndarray:
        """The next row."""
        out = self.features[self.tick % len(self.features)]
        self.tick += 1
        return out


class NoAudience(AudienceSource):
    """No camera: the associator recalls from the operator's face alone."""

    def read(self, operator_frame: int) -> None:
        """Nothing."""
        return None


class CameraAudience(AudienceSource):
    """The robot camera's view of the audience (`camera[:INDEX]`, or `video:PATH` looped in real time): MediaPipe's
    Face Mesh on each image on a thread of its own, the largest face (the nearest person) as the audience, its 68
    points' features. Nobody seen for `stale_s`: None, and the associator recalls from the operator's face alone."""

    def __init__(self, spec: str, stale_s: float = 0.5, width: int = 640) -> None:
        from sensors.frames import open_frames
        from shared.tracking.holistic import open_faces

        self.stale_s = stale_s
        self.frames = open_frames(spec, width, loop=True, flag="--audience")  # a bad spec: said before the models load
        try:
            self.backend = open_faces()
        except BaseException:
            self.frames.close()
            raise
        self._lock = threading.Lock()
        self._newest: tuple[np.ndarray, float] | None = None  # features, monotonic time
        self.images = 0
        self.faces = 0
        self.track_ms = Window()
        self.error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="audience", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import cv2

        try:
            for image, _ in self.frames.images(self._stop):
                t0 = time.perf_counter()
                lm = self.backend.process(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
                self.track_ms.add((time.perf_counter() - t0) * 1e3)
                self.images += 1
                if lm.face is not None:
                    feats = face_features(face_68(lm.face, lm.width, lm.height)[None])[0]
                    self.faces += 1
                    with self._lock:
                        self._newest = (feats, time.monotonic())
        except Exception as exc:  # the thread's edge: the robot goes on without the audience, and says why
            self.error = f"the audience tracker failed: {type(exc).__name__}: {exc}"
            self.frames.note(self.error)

    def read(self, operator_frame: int) -> np.ndarray | None:
        """The newest face's features, if it is recent."""
        with self._lock:
            newest = self._newest
        if newest is None or time.monotonic() - newest[1] > self.stale_s:
            return None
        return newest[0]

    def notes(self) -> list[str]:
        """The camera's news."""
        return self.frames.notes()

    def stats(self) -> dict[str, Any]:
        """Images tracked, the share with a face, the camera's failures, the tracking time."""
        v = self.track_ms.values() if len(self.track_ms) else np.zeros(1)
        return {"source": self.frames.name, "images": self.images,
                "face_frac": round(self.faces / max(self.images, 1), 4),
                "source_failures": self.frames.failures, "source_down_s": round(self.frames.down_s, 2),
                "track_ms_p50": round(float(np.percentile(v, 50)), 2), "error": self.error}

    def close(self) -> None:
        """Stop the camera and the tracker."""
        self._stop.set()
        self.frames.close()
        self._thread.join(10.0)
        self.backend.close()


AUDIENCE_SOURCES: dict[str, Callable[[str, dict[str, Any]], AudienceSource]] = {
    "synthetic": lambda arg, ctx: PlaybackAudience(Playback.build(ctx["scenario"], ctx["seed"], ctx["sequences"],
                                                                  ctx["fps"])),
    "file": lambda arg, ctx: FileAudience(arg, ctx["fps"]),
    "camera": lambda arg, ctx: CameraAudience(f"camera:{arg}" if arg else "camera"),
    "video": lambda arg, ctx: CameraAudience(f"video:{arg}"),
    "none": lambda arg, ctx: NoAudience(),
}


def check_audience(spec: str, registry: dict[str, Callable[[str, dict[str, Any]], AudienceSource]]) -> None:
    """`ConfigError` for what can be told of `--audience` before anything is loaded: the kind, a missing file."""
    kind, _, arg = spec.partition(":")
    if kind not in registry:
        raise ConfigError(f"unknown audience source {spec!r}; known kinds: {sorted(registry)}")
    if kind in ("file", "video") and not Path(arg).is_file():
        raise ConfigError(f"--audience {spec!r}: " + ("a folder, not a file" if Path(arg).is_dir() else "no such file"))


def make_audience(spec: str, registry: dict[str, Callable[[str, dict[str, Any]], AudienceSource]],
                  ctx: dict[str, Any]) -> AudienceSource:
    """`synthetic`, `file:PATH`, `camera[:INDEX]`, `video:PATH` or `none`."""
    check_audience(spec, registry)
    kind, _, arg = spec.partition(":")
    return registry[kind](arg, ctx)
