"""The PLBM encoder (eq. 1-4): a spatial RBM layer, a temporal convolution RBM layer with ReLU, pooling.

Inference is numpy: batched over windows for training and evaluation, and streaming (`EncoderStream`, one frame in,
one style out, O(1) per frame) for the operator client. Training by contrastive divergence is in `fit_encoder.py`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from shared.features import Standardizer
from shared.models.checkpoint import load_npz, resolve, save_npz

KIND = "plbm-encoder"
VERSION = 1
FRAME_HZ = 30.0  # the frame rate the encoders are trained at (experiments/train.py): a window of T frames is T / 30 s,
# so a live source at another rate is resampled to it first (`shared.timeseries.StreamResampler`)


@dataclass(frozen=True)
class EncoderConfig:
    """Sizes of the encoder."""

    n_inputs: int = 18  # features per frame (18 limb values; 136 face values)
    n_spatial: int = 32  # N(1): feature maps of the spatial layer
    n_temporal: int = 30  # N(2): convolution features = the style vector's size
    conv_frames: int = 5  # c: frames per convolution window
    window_frames: int = 25  # T: frames per encoded window
    pooling: Literal["mean", "max", "recency"] = "mean"  # the paper's mean; recency: a causal weighted mean
    recency_half_life_frames: float = 4.0  # recency pooling: a position's weight halves every this many frames back
    # (the style follows a change of gesture sooner: Fig. 11b's transition delay)

    def __post_init__(self) -> None:
        assert 1 <= self.conv_frames <= self.window_frames, "need 1 <= conv_frames <= window_frames"
        assert self.recency_half_life_frames > 0, f"recency_half_life_frames {self.recency_half_life_frames} <= 0"

    @property
    def pool_weights(self) -> np.ndarray:
        """The weighted mean's weights over the convolution positions, oldest first (P,), summing to 1."""
        if self.pooling == "recency":
            w = 0.5 ** ((self.positions - 1 - np.arange(self.positions)) / self.recency_half_life_frames)
        else:
            w = np.ones(self.positions)
        return w / w.sum()

    @property
    def positions(self) -> int:
        """T - c + 1 convolution positions per window."""
        return self.window_frames - self.conv_frames + 1


@dataclass
class Encoder:
    """Trained encoder weights and the statistics it standardizes with."""

    config: EncoderConfig
    input_std: Standardizer  # eq. (27) on the raw features
    w_spatial: np.ndarray  # (N1, F)
    b_spatial: np.ndarray  # (N1,)
    spatial_std: Standardizer  # standardizes h1 before the temporal layer
    w_temporal: np.ndarray  # (N2, c*N1), input ordered oldest frame first
    b_temporal: np.ndarray  # (N2,)
    style_std: Standardizer  # standardizes z (DESIGN §4: the style vectors are standardized)
    meta: dict[str, Any]

    def __post_init__(self) -> None:
        c = self.config
        assert self.w_spatial.shape == (c.n_spatial, c.n_inputs), f"w_spatial {self.w_spatial.shape}"
        want = (c.n_temporal, c.conv_frames * c.n_spatial)
        assert self.w_temporal.shape == want, f"w_temporal {self.w_temporal.shape}, expected {want}"

    @property
    def style_size(self) -> int:
        """Length of a style vector z."""
        return self.config.n_temporal

    def spatial(self, x_hat: np.ndarray) -> np.ndarray:
        """Eq. (1) on standardized inputs (..., F), then standardized: (..., N1)."""
        return self.spatial_std.apply(x_hat @ self.w_spatial.T + self.b_spatial)

    def temporal(self, h1: np.ndarray) -> np.ndarray:
        """Eq. (2) at every position: h1 (B, T, N1) -> h2 (B, T-c+1, N2)."""
        c = self.config.conv_frames
        b, t, n1 = h1.shape
        idx = np.arange(t - c + 1)[:, None] + np.arange(c)[None, :]  # (P, c)
        windows = h1[:, idx].reshape(b, t - c + 1, c * n1)  # (B, P, c*N1)
        return np.maximum(windows @ self.w_temporal.T + self.b_temporal, 0.0)

    def pool(self, h2: np.ndarray) -> np.ndarray:
        """Eq. (3): (B, P, N2) -> (B, N2)."""
        return h2.max(axis=1) if self.config.pooling == "max" else np.einsum("bpn,p->bn", h2, self.config.pool_weights)

    def encode_raw(self, windows: np.ndarray) -> np.ndarray:
        """Eq. (4) without the final standardization: raw features (B, T, F) -> h3 (B, N2)."""
        f = self.config.n_inputs
        assert windows.ndim == 3 and windows.shape[2] == f, f"expected (B, T, {f}), got {windows.shape}"
        return self.pool(self.temporal(self.spatial(self.input_std.apply(windows))))

    def encode(self, windows: np.ndarray) -> np.ndarray:
        """Styles z (B, N2), standardized, of raw feature windows (B, T, F)."""
        return self.style_std.apply(self.encode_raw(windows))

    def encode_sequence(self, features: np.ndarray) -> np.ndarray:
        """The style at every frame of a sequence (T, F) -> (T, N2): window ending at each frame (padded at the start).

        Matches what `EncoderStream` emits frame by frame.
        """
        stream = self.stream()
        return np.stack([stream.push(f) for f in features])

    def stream(self) -> EncoderStream:
        """A frame-by-frame encoder with its own state."""
        return EncoderStream(self)

    # checkpoints -------------------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the encoder to a .npz checkpoint."""
        header = {"kind": KIND, "version": VERSION, "config": asdict(self.config), "meta": self.meta,
                  "input_std": self.input_std.to_dict(), "spatial_std": self.spatial_std.to_dict(),
                  "style_std": self.style_std.to_dict()}
        arrays = {"w_spatial": self.w_spatial, "b_spatial": self.b_spatial, "w_temporal": self.w_temporal,
                  "b_temporal": self.b_temporal}
        return save_npz(path, header, arrays)

    @classmethod
    def from_checkpoint(cls, name_or_path: str | Path) -> Encoder:
        """Load a shipped encoder by name (`gesture`, `face`, ...) or from a path."""
        header, arrays = load_npz(resolve(name_or_path, ".encoder.npz"), KIND)
        return cls(
            config=EncoderConfig(**header["config"]),
            input_std=Standardizer.from_dict(header["input_std"]),
            spatial_std=Standardizer.from_dict(header["spatial_std"]),
            style_std=Standardizer.from_dict(header["style_std"]),
            meta=header.get("meta", {}),
            **{k: arrays[k].astype(np.float64) for k in ("w_spatial", "b_spatial", "w_temporal", "b_temporal")},
        )


class EncoderStream:
    """Streaming eq. (1)-(4): each new frame adds one spatial vector and one convolution position."""

    def __init__(self, encoder: Encoder) -> None:
        self.enc = encoder
        c = encoder.config
        self._h1 = np.zeros((c.conv_frames, c.n_spatial))  # ring of the last c spatial vectors
        self._h2 = np.zeros((c.positions, c.n_temporal))  # ring of the last T-c+1 positions
        self._frames = 0
        # the temporal weights split per frame of the convolution window: (c, N2, N1)
        self._w_t = encoder.w_temporal.reshape(c.n_temporal, c.conv_frames, c.n_spatial).transpose(1, 0, 2).copy()
        self._weights = c.pool_weights

    def reset(self) -> None:
        """Forget the history (a new operator run)."""
        self._frames = 0

    @property
    def ready(self) -> bool:
        """True once a whole window has been seen."""
        return self._frames >= self.enc.config.window_frames

    def push(self, features: np.ndarray) -> np.ndarray:
        """One raw feature frame (F,) in, the current standardized style (N2,) out."""
        enc, c = self.enc, self.enc.config
        h1 = enc.spatial(enc.input_std.apply(features))
        if self._frames == 0:
            self._h1[:] = h1  # pad the start with the first frame, as `encode_sequence` does
        k = self._frames % c.conv_frames
        self._h1[k] = h1
        order = (k + 1 + np.arange(c.conv_frames)) % c.conv_frames  # oldest first
        h2 = np.maximum(np.einsum("cnm,cm->n", self._w_t, self._h1[order]) + enc.b_temporal, 0.0)
        if self._frames == 0:
            self._h2[:] = h2
        self._h2[self._frames % c.positions] = h2
        self._frames += 1
        if c.pooling == "max":
            pooled = self._h2.max(axis=0)
        else:
            order = (self._frames + np.arange(c.positions)) % c.positions  # oldest first (this frame's is newest)
            pooled = self._weights @ self._h2[order]
        return enc.style_std.apply(pooled)
