"""A seeded synthetic scenario both processes play frame by frame: the operator's gesture and face, the audience's face.

The operator client reads the operator's channels; the robot's synthetic audience source reads the audience channel at
the same frame index, so the associator sees real co-occurrences to learn and recall.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from shared.data.scenarios import SCENARIO_SETS

ScenarioKind = Literal["identity", "expression", "demo"]


@dataclass(frozen=True)
class Playback:
    """Frame-aligned channels of a few scenes played back to back (looped)."""

    features: np.ndarray  # (N, 18) operator limb vectors
    face_operator: np.ndarray  # (N, 68, 2)
    face_audience: np.ndarray  # (N, 68, 2)
    labels: np.ndarray  # (N,) operator gesture style
    fps: float

    @classmethod
    def build(cls, kind: ScenarioKind = "identity", seed: int = 0, sequences: int = 2, fps: float = 30.0,
              part_s: tuple[float, float] = (8.0, 10.0)) -> Playback:
        """The same arrays for the same arguments, on any machine."""
        scenes = SCENARIO_SETS[kind](seed=seed, n=sequences, fps=fps, part_s=part_s)
        return cls(
            features=np.concatenate([s.gesture.features() for s in scenes]),
            face_operator=np.concatenate([s.face_operator for s in scenes]),
            face_audience=np.concatenate([s.face_audience for s in scenes]),
            labels=np.concatenate([s.gesture.labels for s in scenes]),
            fps=fps,
        )

    def __len__(self) -> int:
        return len(self.features)

    def index(self, frame: int) -> int:
        """The playback frame of an ever-growing frame count (looped)."""
        return int(frame) % len(self.features)
