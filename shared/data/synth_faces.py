"""Synthetic faces: 68 landmarks (CK+ / iBUG layout) = identity shape + expression, with dynamics.

Landmarks are image-like: x to the right, y down, in units of the interocular distance before projection to pixels.
Expressions follow onset-apex-offset envelopes; eyes blink; the head turns, nods and drifts; a talker's jaw moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.data.openface import NUM_LANDMARKS, FaceClip

EXPRESSIONS: tuple[str, ...] = ("neutral", "happy", "sad", "surprise", "anger", "disgust", "fear")
EXPRESSION_INDEX = {name: i for i, name in enumerate(EXPRESSIONS)}

JAW = np.arange(0, 17)
BROW_R, BROW_L = np.arange(17, 22), np.arange(22, 27)  # subject's right brow is on the image's left
NOSE_BRIDGE, NOSTRILS = np.arange(27, 31), np.arange(31, 36)
EYE_R, EYE_L = np.arange(36, 42), np.arange(42, 48)
MOUTH_OUT, MOUTH_IN = np.arange(48, 60), np.arange(60, 68)
UPPER_LIDS = np.array([37, 38, 43, 44])
LOWER_LIDS = np.array([40, 41, 46, 47])
LOWER_LIP = np.array([55, 56, 57, 58, 59, 65, 66, 67])
CHIN = np.arange(4, 13)


def template() -> np.ndarray:
    """The mean face (68, 3): x right, y down, z towards the camera; interocular distance 1."""
    p = np.zeros((NUM_LANDMARKS, 3))
    phi = np.linspace(0.0, np.pi, 17)
    p[JAW, 0] = -1.45 * np.cos(phi)
    p[JAW, 1] = -0.1 + 1.85 * np.sin(phi) ** 1.2
    p[JAW, 2] = -0.35 + 0.55 * np.sin(phi)
    bx = np.linspace(-1.2, -0.25, 5)
    p[BROW_R, 0], p[BROW_R, 1] = bx, -0.72 - 0.16 * np.sin(np.linspace(0.2, np.pi - 0.4, 5))
    p[BROW_L, 0], p[BROW_L, 1] = -bx[::-1], p[BROW_R, 1][::-1]
    p[BROW_R, 2] = p[BROW_L, 2] = 0.15
    p[NOSE_BRIDGE] = np.stack([np.zeros(4), np.linspace(-0.45, 0.35, 4), np.linspace(0.2, 0.6, 4)], axis=-1)
    p[NOSTRILS] = np.stack([np.linspace(-0.35, 0.35, 5), [0.5, 0.53, 0.56, 0.53, 0.5], [0.35, 0.42, 0.45, 0.42, 0.35]],
                           axis=-1)
    eye = np.array([[-0.25, 0.0], [-0.1, -0.08], [0.1, -0.08], [0.25, 0.0], [0.1, 0.08], [-0.1, 0.08]])
    p[EYE_R, :2] = eye + np.array([-0.5, -0.4])
    p[EYE_L, :2] = eye * [-1, 1] + [0.5, -0.4]
    p[EYE_L, :2] = p[EYE_L, :2][[3, 2, 1, 0, 5, 4]]  # 42 inner corner, 45 outer corner, as in iBUG
    p[EYE_R, 2] = p[EYE_L, 2] = 0.1
    out = [(-0.55, 1.0), (-0.35, 0.9), (-0.15, 0.85), (0.0, 0.87), (0.15, 0.85), (0.35, 0.9), (0.55, 1.0),
           (0.35, 1.12), (0.15, 1.17), (0.0, 1.18), (-0.15, 1.17), (-0.35, 1.12)]
    inner = [(-0.45, 1.0), (-0.15, 0.97), (0.0, 0.97), (0.15, 0.97), (0.45, 1.0), (0.15, 1.03), (0.0, 1.03),
             (-0.15, 1.03)]
    p[MOUTH_OUT, :2], p[MOUTH_IN, :2] = out, inner
    p[MOUTH_OUT, 2], p[MOUTH_IN, 2] = 0.3, 0.28
    return p


def _disp(pairs: dict[tuple[int, ...], tuple[float, float]]) -> np.ndarray:
    d = np.zeros((NUM_LANDMARKS, 3))
    for idx, (dx, dy) in pairs.items():
        d[list(idx), 0] += dx
        d[list(idx), 1] += dy
    return d


def _sym(pairs: dict[tuple[int, ...], tuple[float, float]]) -> dict[tuple[int, ...], tuple[float, float]]:
    """Mirror displacements given for the image-left side (subject's right) onto the other side."""
    mirror = {17: 26, 18: 25, 19: 24, 20: 23, 21: 22, 36: 45, 37: 44, 38: 43, 39: 42, 40: 47, 41: 46,
              48: 54, 49: 53, 50: 52, 59: 55, 58: 56, 60: 64, 61: 63, 67: 65, 31: 35, 32: 34}
    out = dict(pairs)
    for idx, (dx, dy) in pairs.items():
        out[tuple(mirror[i] for i in idx)] = (-dx, dy)
    return out


# Displacements at full intensity (y down: negative y moves up).
EXPRESSION_DISPLACEMENTS: dict[str, np.ndarray] = {
    "neutral": np.zeros((NUM_LANDMARKS, 3)),
    "happy": _disp(_sym({(48,): (-0.12, -0.16), (49,): (-0.03, -0.06), (59,): (-0.03, -0.02), (41, 40): (0.0, -0.05),
                         (60,): (-0.1, -0.1)}) | {(66, 57): (0.0, 0.06), (65, 67): (0.0, 0.05)}),
    "sad": _disp(_sym({(48,): (0.04, 0.12), (21,): (0.02, -0.13), (20,): (0.0, -0.06), (17,): (0.0, 0.05),
                       (37, 38): (0.0, 0.03), (60,): (0.03, 0.08)})),
    "surprise": _disp(_sym({(17, 18, 19, 20, 21): (0.0, -0.22), (37, 38): (0.0, -0.07), (48,): (0.05, 0.08),
                            (40, 41): (0.0, 0.02)})
                      | {tuple(CHIN): (0.0, 0.22), tuple(LOWER_LIP): (0.0, 0.3), (57,): (0.0, 0.05)}),
    "anger": _disp(_sym({(21,): (0.08, 0.16), (20,): (0.05, 0.1), (19,): (0.02, 0.06), (37, 38): (0.0, -0.03),
                         (31,): (-0.05, 0.0), (48,): (0.04, 0.02)})
                   | {(50, 51, 52, 61, 62, 63): (0.0, 0.03), (56, 57, 58, 65, 66, 67): (0.0, -0.03)}),
    "disgust": _disp(_sym({(49, 50): (0.0, -0.12), (61,): (0.0, -0.08), (31, 32): (0.0, -0.06), (21, 20): (0.03, 0.07),
                           (48,): (0.0, 0.05), (40, 41): (0.0, -0.04)})
                     | {(51, 62): (0.0, -0.12), (33,): (0.0, -0.06)}),
    "fear": _disp(_sym({(20, 21): (0.05, -0.15), (17, 18, 19): (0.0, -0.1), (37, 38): (0.0, -0.08),
                        (48,): (-0.15, 0.03), (60,): (-0.12, 0.02)}) | {tuple(LOWER_LIP): (0.0, 0.12)}),
}


@dataclass(frozen=True)
class Identity:
    """A person's face shape: the template deformed by a few seeded shape factors."""

    shape: np.ndarray  # (68, 3)

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Identity:
        """A random face."""
        p = template().copy()
        f = rng.normal(0.0, 1.0, 8)
        p[JAW, 0] *= 1.0 + 0.10 * f[0]  # face width
        p[JAW, 1] = -0.1 + (p[JAW, 1] + 0.1) * (1.0 + 0.10 * f[1])  # face length
        for eye, sign in ((EYE_R, -1), (EYE_L, 1)):
            c = p[eye, :2].mean(axis=0)
            p[eye, :2] = c + (p[eye, :2] - c) * (1.0 + 0.12 * f[2]) + [sign * 0.05 * f[3], 0.0]
        p[NOSE_BRIDGE, 1] *= 1.0 + 0.1 * f[4]
        p[NOSTRILS, 0] *= 1.0 + 0.12 * f[5]
        mouth = np.concatenate([MOUTH_OUT, MOUTH_IN])
        p[mouth, 0] *= 1.0 + 0.12 * f[6]
        p[np.concatenate([BROW_R, BROW_L]), 1] += 0.06 * f[7]
        p[:, :2] += rng.normal(0.0, 0.015, (NUM_LANDMARKS, 2))
        return cls(p)


def _smooth(n: int, rng: np.random.Generator, scale: float, corr_frames: int) -> np.ndarray:
    k = max(corr_frames, 1)
    raw = rng.normal(0.0, 1.0, n + 4 * k)
    kernel = np.exp(-0.5 * (np.arange(-2 * k, 2 * k + 1) / k) ** 2)
    return scale * np.convolve(raw, kernel / np.sqrt(np.sum(kernel**2)), mode="same")[2 * k : 2 * k + n]


def expression_track(labels: np.ndarray, fps: float, rng: np.random.Generator, onset_s: float = 0.5) -> np.ndarray:
    """Per-frame intensity (T, 7) of each expression: onset-apex-offset around each labelled stretch, with wobble."""
    n = len(labels)
    out = np.zeros((n, len(EXPRESSIONS)))
    start = 0
    for i in range(1, n + 1):
        if i == n or labels[i] != labels[start]:
            k = int(labels[start])
            if k != EXPRESSION_INDEX["neutral"]:
                t = np.arange(n) / fps
                t0, t1 = start / fps, i / fps
                up = np.clip((t - t0) / onset_s, 0, 1)
                down = np.clip((t1 - t) / onset_s, 0, 1)
                e = np.minimum(up, down)
                apex = float(rng.uniform(0.7, 1.0))
                out[:, k] = np.maximum(out[:, k], apex * e * e * (3 - 2 * e))
            start = i
    return np.clip(out * (1.0 + _smooth(n, rng, 0.08, 30))[:, None], 0.0, 1.2)


@dataclass(frozen=True)
class FaceSynth:
    """Generator of face landmark streams."""

    fps: float = 30.0
    pixels_per_unit: float = 60.0
    noise_px: float = 0.8
    blinks_per_s: float = 0.3

    def stream(self, identity: Identity, expression_labels: np.ndarray, rng: np.random.Generator,
               talking: bool = False, name: str = "face") -> FaceClip:
        """Landmarks (T, 68, 2) in pixels for a labelled expression sequence (T,) of `EXPRESSIONS` indices."""
        n = len(expression_labels)
        intensity = expression_track(np.asarray(expression_labels), self.fps, rng)
        shape = np.broadcast_to(identity.shape, (n, NUM_LANDMARKS, 3)).copy()
        for k, name_k in enumerate(EXPRESSIONS):
            if name_k != "neutral":
                shape += intensity[:, k, None, None] * EXPRESSION_DISPLACEMENTS[name_k]
        shape[:, UPPER_LIDS, 1] += 0.15 * self._blinks(n, rng)[:, None]
        if talking:
            jaw = np.clip(_smooth(n, rng, 0.10, 3) + 0.05, 0.0, 0.25)
            shape[:, CHIN, 1] += jaw[:, None]
            shape[:, LOWER_LIP, 1] += 1.2 * jaw[:, None]
        yaw, pitch, roll = (_smooth(n, rng, s, 40) for s in (0.06, 0.04, 0.03))
        points = np.einsum("tij,tkj->tki", _rotations(yaw, pitch, roll), shape)
        offset = np.stack([320 + _smooth(n, rng, 8.0, 60), 240 + _smooth(n, rng, 6.0, 60)], axis=-1)
        scale = self.pixels_per_unit * (1.0 + _smooth(n, rng, 0.03, 90))
        pixels = points[..., :2] * scale[:, None, None] + offset[:, None, :]
        pixels += rng.normal(0.0, self.noise_px, pixels.shape)
        return FaceClip(name, pixels, self.fps, "synthetic")

    def _blinks(self, n: int, rng: np.random.Generator) -> np.ndarray:
        closed = np.zeros(n)
        t = rng.exponential(1.0 / self.blinks_per_s) * self.fps
        while t < n:
            length = rng.uniform(4, 7)
            idx = np.arange(int(t), min(int(t + length), n))
            closed[idx] = np.sin(np.pi * (idx - t) / length).clip(0, 1)
            t += rng.exponential(1.0 / self.blinks_per_s) * self.fps + length
        return closed


def _rotations(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) = Rz(roll) Rx(pitch) Ry(yaw)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    one, zero = np.ones_like(yaw), np.zeros_like(yaw)
    ry = np.stack([np.stack([cy, zero, sy], -1), np.stack([zero, one, zero], -1), np.stack([-sy, zero, cy], -1)], -2)
    rx = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, cp, -sp], -1), np.stack([zero, sp, cp], -1)], -2)
    rz = np.stack([np.stack([cr, -sr, zero], -1), np.stack([sr, cr, zero], -1), np.stack([zero, zero, one], -1)], -2)
    return rz @ rx @ ry
