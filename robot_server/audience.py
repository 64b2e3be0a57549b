"""The robot camera's view of the audience: face features (136,) per tick, from a registry of sources."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from shared.data.openface import load_openface
from shared.data.playback import Playback
from shared.errors import ConfigError
from shared.face_features import face_features


class AudienceSource(ABC):
    """Face features of the audience for the operator's current scenario frame (or None)."""

    @abstractmethod
    def read(self, operator_frame: int) -> np.ndarray | None:
        """Features (136,) now."""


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


AUDIENCE_SOURCES: dict[str, Callable[[str, dict[str, Any]], AudienceSource]] = {
    "synthetic": lambda arg, ctx: PlaybackAudience(Playback.build(ctx["scenario"], ctx["seed"], ctx["sequences"],
                                                                  ctx["fps"])),
    "file": lambda arg, ctx: FileAudience(arg, ctx["fps"]),
    "none": lambda arg, ctx: NoAudience(),
}


def make_audience(spec: str, registry: dict[str, Callable[[str, dict[str, Any]], AudienceSource]],
                  ctx: dict[str, Any]) -> AudienceSource:
    """`synthetic`, `file:PATH` or `none`."""
    kind, _, arg = spec.partition(":")
    if kind not in registry:
        raise ConfigError(f"unknown audience source {spec!r}; known kinds: {sorted(registry)}")
    if kind == "file" and not Path(arg).exists():
        raise ConfigError(f"audience source {spec!r}: no such file")
    return registry[kind](arg, ctx)
