"""Safety boundaries in the torso frame: where commanded arm points may go (eq. 32)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from shared.errors import ConfigError


class Boundary(ABC):
    """A region of allowed arm points (torso frame, metres)."""

    kind: ClassVar[str]

    @abstractmethod
    def outside(self, points: np.ndarray) -> np.ndarray:
        """Per-constraint violations (..., P, K) as booleans for points (..., P, 3)."""

    @abstractmethod
    def clamp(self, points: np.ndarray) -> np.ndarray:
        """The nearest allowed points (..., P, 3)."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description; `boundary_from_dict` reads it."""

    def count(self, points: np.ndarray) -> int:
        """Eq. (32): the number of (point, constraint, frame) values outside."""
        return int(np.count_nonzero(self.outside(points)))


@dataclass(frozen=True)
class Box(Boundary):
    """An axis-aligned box: a point collides where a coordinate is >= upper or <= lower (eq. 32)."""

    lower_m: tuple[float, float, float]
    upper_m: tuple[float, float, float]
    kind: ClassVar[str] = "box"

    def __post_init__(self) -> None:
        if any(lo >= hi for lo, hi in zip(self.lower_m, self.upper_m, strict=True)):
            raise ConfigError(f"box lower {self.lower_m} must be below upper {self.upper_m} on every axis")

    def outside(self, points: np.ndarray) -> np.ndarray:
        """Violations per axis (..., P, 3)."""
        return (points >= np.asarray(self.upper_m)) | (points <= np.asarray(self.lower_m))

    def shrunk(self, margin_m: float) -> Box:
        """The box `margin_m` inside this one on every face."""
        m = margin_m
        return Box(tuple(v + m for v in self.lower_m), tuple(v - m for v in self.upper_m))  # type: ignore[arg-type]

    def clamp(self, points: np.ndarray, margin_m: float = 1e-4) -> np.ndarray:
        """Clip every coordinate just inside the box."""
        return np.clip(points, np.asarray(self.lower_m) + margin_m, np.asarray(self.upper_m) - margin_m)

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"kind": self.kind, "lower_m": list(self.lower_m), "upper_m": list(self.upper_m)}


# In front of a seated robot: a table top below the chest, an audience further forward, a ceiling over the head.
# Chosen so that unconstrained waving, pointing and presenting really cross it (DESIGN §6).
DEFAULT_BOUNDARY = Box(lower_m=(-0.65, -0.62, -0.30), upper_m=(0.65, 0.30, 0.42))

# No constraint within reach: for experiments where the boundary is not the question (dropout, association).
UNBOUNDED = Box(lower_m=(-10.0, -10.0, -10.0), upper_m=(10.0, 10.0, 10.0))

BOUNDARIES: dict[str, type[Boundary]] = {"box": Box}


def boundary_from_dict(d: dict[str, Any]) -> Boundary:
    """Inverse of `Boundary.to_dict`."""
    kind = d.get("kind")
    if kind not in BOUNDARIES:
        raise ConfigError(f"unknown boundary kind {kind!r}; known: {sorted(BOUNDARIES)}")
    args = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k != "kind"}
    return BOUNDARIES[kind](**args)
