"""Face features: 68 landmarks normalized for position, scale and in-plane rotation (T, 136)."""

from __future__ import annotations

import numpy as np

from shared.errors import DataError

NUM_LANDMARKS = 68
NUM_FACE_FEATURES = 2 * NUM_LANDMARKS
_EYE_R, _EYE_L = slice(36, 42), slice(42, 48)


def face_features(landmarks: np.ndarray) -> np.ndarray:
    """Normalize landmarks (T, 68, 2) [any units, image axes] into features (T, 136).

    Centred on the landmarks' mean, scaled by the interocular distance, rotated so the eyes are level. Identity
    (shape) and expression both survive; head position, size in the image and roll do not.
    """
    if landmarks.ndim != 3 or landmarks.shape[1:] != (NUM_LANDMARKS, 2):
        raise DataError(f"expected face landmarks (T, 68, 2), got {landmarks.shape}")
    if not np.isfinite(landmarks).all():
        raise DataError("face landmarks contain NaN or Inf")
    eye_r = landmarks[:, _EYE_R].mean(axis=1)  # (T, 2)
    eye_l = landmarks[:, _EYE_L].mean(axis=1)
    axis = eye_l - eye_r
    dist = np.linalg.norm(axis, axis=-1)
    if (dist < 1e-6).any():
        raise DataError("face landmarks with coincident eyes")
    c, s = axis[:, 0] / dist, axis[:, 1] / dist
    rot = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)  # (T, 2, 2) undoes the roll
    centred = landmarks - landmarks.mean(axis=1, keepdims=True)
    out = np.einsum("tij,tkj->tki", rot, centred) / dist[:, None, None]
    return out.reshape(len(landmarks), NUM_FACE_FEATURES)
