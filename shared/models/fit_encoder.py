"""Training the encoder (§3.2) layer by layer with contrastive divergence, and scoring it with objective (28)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch

from shared.features import Standardizer
from shared.models.encoder import Encoder, EncoderConfig
from shared.models.rbm import RBM, RBMConfig


@dataclass(frozen=True)
class EncoderTrainConfig:
    """Encoder training: the architecture and each layer's CD schedule."""

    encoder: EncoderConfig = EncoderConfig()
    spatial: RBMConfig = RBMConfig(n_hidden=32, hidden="binary", epochs=15, lr=0.005)
    temporal: RBMConfig = RBMConfig(n_hidden=30, hidden="relu", epochs=15, lr=0.002, sparsity_target=0.2)
    max_windows: int = 40000  # windows sampled for the temporal layer
    seed: int = 0  # torch's, the window sampling's and the RBMs' random numbers (the spatial's; +1 the temporal's)


def windows_of(sequences: list[np.ndarray], frames: int, stride: int = 1) -> np.ndarray:
    """All windows (N, frames, F) of the sequences (each (T, F)), with a stride."""
    out = [np.lib.stride_tricks.sliding_window_view(s, frames, axis=0).transpose(0, 2, 1)[::stride]
           for s in sequences if len(s) >= frames]
    return np.concatenate(out) if out else np.zeros((0, frames, sequences[0].shape[1]))


def fit_encoder(sequences: list[np.ndarray], cfg: EncoderTrainConfig = EncoderTrainConfig(),
                progress: Callable[[str, int, float], None] | None = None, meta: dict[str, Any] | None = None
                ) -> Encoder:
    """Train an encoder on raw feature sequences (each (T, F)).

    The spatial RBM learns from single frames, the temporal RBM from c-frame windows of standardized spatial outputs;
    then the pooled outputs of all training windows give the style statistics.
    """
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    ec = replace(cfg.encoder, n_spatial=cfg.spatial.n_hidden, n_temporal=cfg.temporal.n_hidden)
    frames = np.concatenate(sequences)
    input_std = Standardizer.fit(frames)
    x_hat = input_std.apply(frames)

    spatial = RBM(ec.n_inputs, cfg.spatial, seed=cfg.seed)
    spatial.fit(x_hat, None if progress is None else (lambda e, err: progress("spatial", e, err)))
    w_s, b_s = spatial.numpy()
    h1_all = x_hat @ w_s.T + b_s
    spatial_std = Standardizer.fit(h1_all)

    h1_seqs = [spatial_std.apply(input_std.apply(s) @ w_s.T + b_s) for s in sequences]
    conv = windows_of(h1_seqs, ec.conv_frames)  # (N, c, N1), oldest first
    if len(conv) > cfg.max_windows:
        conv = conv[rng.choice(len(conv), cfg.max_windows, replace=False)]
    temporal = RBM(ec.conv_frames * ec.n_spatial, cfg.temporal, seed=cfg.seed + 1)
    temporal.fit(conv.reshape(len(conv), -1),
                 None if progress is None else (lambda e, err: progress("temporal", e, err)))
    w_t, b_t = temporal.numpy()

    enc = Encoder(ec, input_std, w_s, b_s, spatial_std, w_t, b_t, Standardizer(np.zeros(ec.n_temporal),
                  np.ones(ec.n_temporal)), meta=dict(meta or {}))
    enc.style_std = style_statistics(enc, sequences)
    return enc


def style_statistics(enc: Encoder, sequences: list[np.ndarray]) -> Standardizer:
    """The statistics z is standardized with: the pooled outputs of the sequences' windows (every 4th)."""
    w = enc.config.window_frames
    raw = [enc.encode_raw(windows_of([s], w, stride=4)) for s in sequences if len(s) >= w]
    return Standardizer.fit(np.concatenate(raw))


def repooled(enc: Encoder, config: EncoderConfig, sequences: list[np.ndarray]) -> Encoder:
    """A trained encoder with `config`'s pooling (its weights unchanged), its style statistics refit on the
    sequences; the encoder itself when the pooling is the same."""
    if (config.pooling, config.recency_half_life_frames) == (enc.config.pooling, enc.config.recency_half_life_frames):
        return enc
    c = replace(enc.config, pooling=config.pooling, recency_half_life_frames=config.recency_half_life_frames)
    out = replace(enc, config=c, meta={**enc.meta, "repooled_from": asdict(enc.config)})
    out.style_std = style_statistics(out, sequences)
    return out


def objective(enc: Encoder, sequences: list[np.ndarray], labels: list[np.ndarray]) -> dict[str, float]:
    """Objective (28) on validation data: intra/inter style distance ratio + temporal reconstruction + sparsity.

    labels: per-frame style labels of each sequence; a window's style is its last frame's.
    """
    c = enc.config
    zs, ys, recon = [], [], []
    w_t = torch.as_tensor(enc.w_temporal, dtype=torch.float32)
    for seq, lab in zip(sequences, labels, strict=True):
        if len(seq) < c.window_frames:
            continue
        win = windows_of([seq], c.window_frames, stride=2)
        zs.append(enc.encode(win))
        ys.append(lab[c.window_frames - 1 :: 2][: len(win)])
        h1 = enc.spatial(enc.input_std.apply(seq))
        conv = torch.as_tensor(windows_of([h1], c.conv_frames).reshape(-1, c.conv_frames * c.n_spatial),
                               dtype=torch.float32)
        h2 = torch.relu(conv @ w_t.T + torch.as_tensor(enc.b_temporal, dtype=torch.float32))
        # the reconstruction of the temporal layer's input through its transposed weights (the RBM's down pass)
        back = h2 @ w_t
        recon.append(float(((back - conv) ** 2).mean()))
    z, y = np.concatenate(zs), np.concatenate(ys)
    centroids = {k: z[y == k].mean(axis=0) for k in np.unique(y)}
    intra = float(np.mean([np.linalg.norm(z[y == k] - m, axis=1).mean() for k, m in centroids.items()]))
    cs = np.stack(list(centroids.values()))
    pair = np.linalg.norm(cs[:, None] - cs[None], axis=-1)
    inter = float(pair[np.triu_indices(len(cs), 1)].mean()) if len(cs) > 1 else 1.0
    raw = enc.style_std.invert(z)
    sparsity = float(np.mean(raw > 1e-6))
    ratio = intra / max(inter, 1e-9)
    recon_err = float(np.mean(recon))
    return {"intra_inter_ratio": ratio, "temporal_recon": recon_err, "sparsity": sparsity,
            "objective": ratio + recon_err + sparsity}
