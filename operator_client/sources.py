"""Where the operator's skeleton and face come from: a registry of sources picked by `kind[:arg]`."""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from shared.data.load import load_clips
from shared.data.openface import load_openface
from shared.errors import ConfigError, PlbmError
from shared.features import limb_vectors
from shared.skeleton import JOINTS, fill_torso, map_joint_names, place_hand_tips, require_joints, to_canonical
from shared.wire import SkeletonFrame, WireError


class SkeletonSource(ABC):
    """Yields the operator's limb-vector features (18,) once per capture frame, or None when none is new."""

    @abstractmethod
    def read(self) -> np.ndarray | None:
        """The newest frame's features."""

    def close(self) -> None:  # noqa: B027 (most sources hold nothing)
        """Release what the source holds."""


class FaceSource(ABC):
    """Yields the operator's 68 face landmarks (68, 2) per frame, or None."""

    @abstractmethod
    def read(self) -> np.ndarray | None:
        """The newest landmarks."""

    def close(self) -> None:  # noqa: B027 (most sources hold nothing)
        """Release what the source holds."""


class Looped:
    """Frames of an array in order, from the start again at the end: what the recorded sources share."""

    def __init__(self, frames: np.ndarray) -> None:
        if len(frames) == 0:
            raise ConfigError("a source with no frames")
        self.frames = frames
        self.frame = 0

    def read(self) -> np.ndarray:
        """Next frame."""
        out = self.frames[self.frame % len(self.frames)]
        self.frame += 1
        return out


class LoopedSkeleton(Looped, SkeletonSource):
    """Recorded limb-vector features (T, 18), looped: the synthetic scenario's operator, or a recording."""


class LoopedFace(Looped, FaceSource):
    """Recorded face landmarks (T, 68, 2), looped: the synthetic scenario's operator face, or an OpenFace CSV."""


class NoFace(FaceSource):
    """No face camera: frames carry no face style."""

    def read(self) -> None:
        """Nothing."""
        return None


class ZenohSkeleton(SkeletonSource):
    """Raw skeleton frames (`shared.wire.SkeletonFrame`) that an external tracker publishes on a Zenoh key."""

    def __init__(self, session: Any, key: str) -> None:
        self._lock = threading.Lock()
        self._slot: np.ndarray | None = None
        self.rejected = 0
        self.last_error = ""
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            frame = SkeletonFrame.decode(sample.payload.to_bytes())
            names = frame.names or JOINTS
            mapping = map_joint_names(names)
            require_joints(mapping)
            joints = fill_torso(place_hand_tips(to_canonical(frame.joints[None], mapping)))
            feats = limb_vectors(joints)[0]
        except (WireError, PlbmError) as exc:
            self.rejected += 1
            self.last_error = str(exc)
            return
        with self._lock:
            self._slot = feats

    def read(self) -> np.ndarray | None:
        """The newest tracker frame, once."""
        with self._lock:
            out, self._slot = self._slot, None
        return out

    def close(self) -> None:
        """Undeclare the subscriber."""
        self._sub.undeclare()


SourceFactory = Callable[[str, dict[str, Any]], Any]

SKELETON_SOURCES: dict[str, SourceFactory] = {
    # the synthetic operator plays the scenario frame by frame, in step with the robot's synthetic audience
    "synthetic": lambda arg, ctx: LoopedSkeleton(ctx["playback"].features),
    "file": lambda arg, ctx: LoopedSkeleton(np.concatenate([c.features() for c in load_clips([arg], fps=ctx["fps"])])),
    "zenoh": lambda arg, ctx: ZenohSkeleton(ctx["session"], arg or ctx["tracker_key"]),
}
FACE_SOURCES: dict[str, SourceFactory] = {
    "synthetic": lambda arg, ctx: LoopedFace(ctx["playback"].face_operator),
    "file": lambda arg, ctx: LoopedFace(load_openface(arg, fps=ctx["fps"]).landmarks),
    "none": lambda arg, ctx: NoFace(),
}


def make_source(spec: str, registry: dict[str, SourceFactory], ctx: dict[str, Any]) -> Any:
    """Build a source from `kind` or `kind:arg` (e.g. `file:clip.bvh`, `zenoh:plbm/default/tracker/skeleton`)."""
    kind, _, arg = spec.partition(":")
    if kind not in registry:
        raise ConfigError(f"unknown source {spec!r}; known kinds: {sorted(registry)} (e.g. file:PATH)")
    if kind == "file" and not (arg and Path(arg).exists()):
        raise ConfigError(f"source {spec!r}: no such file")
    return registry[kind](arg, ctx)
