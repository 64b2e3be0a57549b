"""The canonical clip: skeleton frames in the Kinect v1 layout at a uniform rate, with optional style labels."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from shared.features import LIMB_NAMES, limb_lengths, limb_vectors, to_torso_frame
from shared.skeleton import INDEX, JOINTS, JointMapping


@dataclass
class Clip:
    """One take: canonical joints (T, 20, 3) [m] at `fps`, in the source's world frame."""

    name: str
    joints: np.ndarray  # (T, 20, 3) metres
    fps: float
    format: str = "unknown"
    mapping: JointMapping | None = None
    labels: np.ndarray | None = None  # (T,) style index per frame, or None
    style_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        assert self.joints.ndim == 3 and self.joints.shape[1:] == (20, 3), (
            f"{self.name}: expected joints (T, 20, 3), got {self.joints.shape}"
        )
        if self.labels is not None:
            assert len(self.labels) == len(self.joints), f"{self.name}: labels and joints differ in length"

    @property
    def frames(self) -> int:
        """Number of frames."""
        return len(self.joints)

    @property
    def duration_s(self) -> float:
        """Duration [s] from the first to the last frame's start, plus one frame."""
        return self.frames / self.fps

    def features(self) -> np.ndarray:
        """The 18 unit limb-vector features (T, 18) of eq. (26), in the torso frame."""
        return limb_vectors(self.joints)

    def clean_features(self) -> np.ndarray | None:
        """The noise-free limb vectors (T, 18) where the source knows them (the synthetic sensor model), else None."""
        clean = self.meta.get("clean_joints")
        return None if clean is None else limb_vectors(np.asarray(clean))

    def summary(self) -> dict[str, Any]:
        """The facts `plbm-data inspect` reports."""
        lengths = limb_lengths(self.joints)
        local = to_torso_frame(self.joints)
        hands_y = local[:, [INDEX["HandLeft"], INDEX["HandRight"]], 1]  # (T, 2), y up from the shoulder line
        mapped = self.mapping.mapped if self.mapping else list(JOINTS)
        return {
            "name": self.name,
            "format": self.format,
            "fps": round(float(self.fps), 4),
            "frames": self.frames,
            "duration_s": round(self.duration_s, 4),
            "joints_mapped": mapped,
            "joints_missing": [n for n in JOINTS if n not in mapped],
            "limb_lengths_m": {n: round(float(v), 4) for n, v in zip(LIMB_NAMES, lengths, strict=True)
                               if not n.startswith("hand")},
            "hand_length_m": round(float(np.mean(lengths[[2, 5]])), 4),
            "hand_above_shoulder_frac": round(float(np.mean((hands_y > 0).any(axis=1))), 4),
            **({"units": self.meta["units"]} if "units" in self.meta else {}),
            **{k: self.meta[k] for k in ("tracked_frac", "face_frac", "never_tracked", "glitches", "cut_short_line")
               if k in self.meta},
        }
