"""Gesture features: the torso frame, the 18-value limb-vector features of eq. (26) and their standardization (27)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from shared.errors import SkeletonError
from shared.skeleton import ARM_CHAINS, INDEX, MIRROR_PERMUTATION

NUM_LIMBS = 6
NUM_FEATURES = 3 * NUM_LIMBS  # 18
LIMB_NAMES: tuple[str, ...] = (
    "upper_arm_l", "forearm_l", "hand_l", "upper_arm_r", "forearm_r", "hand_r",
)  # fmt: skip


def torso_frames(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The torso frame per frame: origin at the shoulder centre, x right, y up (spine), z forward.

    Args:
        joints: canonical joints (T, 20, 3) in any world frame (metres).

    Returns:
        origin (T, 3) and axes (T, 3, 3) whose rows are the x, y, z unit axes in world coordinates.
    """
    assert joints.ndim == 3 and joints.shape[1:] == (20, 3), f"expected (T, 20, 3), got {joints.shape}"
    left, right = joints[:, INDEX["ShoulderLeft"]], joints[:, INDEX["ShoulderRight"]]
    origin = 0.5 * (left + right)  # (T, 3)
    x = right - left
    x /= np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-9)
    up = origin - joints[:, INDEX["HipCenter"]]
    if not np.isfinite(up).all():
        raise SkeletonError("the torso frame needs HipCenter (or both hips) to find the spine direction")
    y = up - np.sum(up * x, axis=-1, keepdims=True) * x
    y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1e-9)
    # For a body with right r, up u and forward f in a right-handed world, r = f x u, so f = u x r.
    z = np.cross(y, x)
    return origin, np.stack([x, y, z], axis=1)


def to_torso_frame(joints: np.ndarray) -> np.ndarray:
    """Express every joint in its frame's torso frame (T, 20, 3): invariant to global rotation and translation."""
    origin, axes = torso_frames(joints)
    return np.einsum("tij,tkj->tki", axes, joints - origin[:, None, :])


def limb_vectors(joints: np.ndarray) -> np.ndarray:
    """The 18 limb-vector features of eq. (26), in the torso frame (T, 18).

    Unit vectors shoulder->elbow, elbow->wrist, wrist->hand tip; left arm then right arm.
    """
    local = to_torso_frame(joints)
    vecs = []
    for chain in ARM_CHAINS:
        for a, b in itertools.pairwise(chain):
            vecs.append(local[:, b] - local[:, a])
    v = np.stack(vecs, axis=1)  # (T, 6, 3)
    norms = np.linalg.norm(v, axis=-1, keepdims=True)
    if (norms < 1e-6).any():
        raise SkeletonError("a limb has zero length in some frame: the hand tip coincides with the wrist?")
    return (v / norms).reshape(len(joints), NUM_FEATURES)


def limb_lengths(joints: np.ndarray) -> np.ndarray:
    """Median length of each of the six limbs (6,) in the units of `joints`."""
    lengths = []
    for chain in ARM_CHAINS:
        for a, b in itertools.pairwise(chain):
            lengths.append(np.nanmedian(np.linalg.norm(joints[:, b] - joints[:, a], axis=-1)))
    return np.asarray(lengths)


def shoulder_width(joints: np.ndarray) -> float:
    """Median distance between the shoulders."""
    d = joints[:, INDEX["ShoulderRight"]] - joints[:, INDEX["ShoulderLeft"]]
    return float(np.nanmedian(np.linalg.norm(d, axis=-1)))


def renormalize(features: np.ndarray) -> np.ndarray:
    """Re-project each of the six limb vectors onto the unit sphere (eq. 12); (..., 18) -> (..., 18)."""
    v = features.reshape(*features.shape[:-1], NUM_LIMBS, 3)
    norm = np.sqrt(np.add.reduce(v * v, axis=-1, keepdims=True))  # np.linalg.norm's sum, without its overhead
    return (v / np.maximum(norm, 1e-9)).reshape(features.shape)


def slerp(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """Spherical interpolation of each of the six limb vectors from a (w = 0) to b (w = 1); (..., 18).

    Unlike a renormalized linear blend it moves at an even angular rate, also between nearly opposite directions.
    """
    va = a.reshape(*a.shape[:-1], NUM_LIMBS, 3)
    vb = b.reshape(*b.shape[:-1], NUM_LIMBS, 3)
    cos = np.clip(np.sum(va * vb, axis=-1, keepdims=True), -1.0, 1.0)
    # the part of b orthogonal to a gives the rotation plane; for (anti)parallel vectors pick any orthogonal axis
    ortho = vb - cos * va
    norm = np.linalg.norm(ortho, axis=-1, keepdims=True)
    angle = np.arctan2(norm, cos)  # accurate at small angles, where arccos(cos) loses half the digits
    fallback = np.cross(va, np.array([0.0, 0.0, 1.0]))
    degenerate = np.linalg.norm(fallback, axis=-1, keepdims=True) < 1e-6
    fallback = np.where(degenerate, np.cross(va, [1.0, 0.0, 0.0]), fallback)
    ortho = np.where(norm > 1e-9, ortho / np.maximum(norm, 1e-12),
                     fallback / np.linalg.norm(fallback, axis=-1, keepdims=True))
    out = np.cos(w * angle) * va + np.sin(w * angle) * ortho
    return out.reshape(a.shape)


def mirror(features: np.ndarray) -> np.ndarray:
    """Mirror limb-vector features: swap the left and right arm and flip x. (..., 18) -> (..., 18)."""
    v = features.reshape(*features.shape[:-1], 2, 3, 3).copy()  # (..., arm, limb, xyz)
    v = v[..., ::-1, :, :]
    v[..., 0] *= -1.0
    return v.reshape(features.shape)


def mirror_joints(joints_local: np.ndarray) -> np.ndarray:
    """Mirror torso-frame joints (T, 20, 3): swap left/right joints and flip x."""
    out = joints_local[:, MIRROR_PERMUTATION].copy()
    out[..., 0] *= -1.0
    return out


@dataclass(frozen=True)
class ArmGeometry:
    """Limb lengths [m] (upper arm, forearm, hand; left then right) and the shoulder width [m]."""

    lengths_m: tuple[float, float, float, float, float, float] = (0.28, 0.25, 0.07, 0.28, 0.25, 0.07)
    shoulder_width_m: float = 0.36

    @classmethod
    def from_joints(cls, joints: np.ndarray) -> ArmGeometry:
        """Measure the geometry of a skeleton (T, 20, 3) in metres."""
        lengths = tuple(float(x) for x in limb_lengths(joints))
        return cls(lengths_m=lengths, shoulder_width_m=shoulder_width(joints))  # type: ignore[arg-type]


DEFAULT_GEOMETRY = ArmGeometry()


def arm_points(features: np.ndarray, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """Rebuild arm points from unit limb vectors: the inverse of `limb_vectors`.

    Args:
        features: unit limb vectors (..., 18) (not standardized).
        geometry: limb lengths and shoulder width [m].

    Returns:
        points (..., 2, 4, 3) in the torso frame [m]: per arm (left, right) shoulder, elbow, wrist, hand tip.
        The shoulders sit at x = -/+ shoulder_width_m / 2 on the shoulder line.
    """
    v = features.reshape(*features.shape[:-1], 2, 3, 3)  # (..., arm, limb, xyz)
    lengths = np.asarray(geometry.lengths_m).reshape(2, 3, 1)
    half = 0.5 * geometry.shoulder_width_m
    shoulders = np.array([[-half, 0.0, 0.0], [half, 0.0, 0.0]])  # (arm, xyz)
    steps = np.cumsum(v * lengths, axis=-2)  # (..., arm, 3, xyz)
    base = np.broadcast_to(shoulders, (*features.shape[:-1], 2, 3))[..., None, :]
    return np.concatenate([base, base + steps], axis=-2)


@dataclass(frozen=True)
class Standardizer:
    """Per-feature standardization of eq. (27): x_hat = (x - mean) / std."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray, min_std: float = 1e-3) -> Standardizer:
        """Statistics of x (N, F); std is floored at `min_std` so constant features stay finite."""
        flat = x.reshape(-1, x.shape[-1])
        return cls(mean=flat.mean(axis=0), std=np.maximum(flat.std(axis=0), min_std))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Standardize (..., F)."""
        return (x - self.mean) / self.std

    def invert(self, x_hat: np.ndarray) -> np.ndarray:
        """Undo the standardization (..., F)."""
        return x_hat * self.std + self.mean

    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists, for checkpoints and JSON."""
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, list[float]]) -> Standardizer:
        """Inverse of `to_dict`."""
        return cls(mean=np.asarray(d["mean"], dtype=np.float64), std=np.asarray(d["std"], dtype=np.float64))
