"""Restricted Boltzmann machines with Gaussian visible units, trained by contrastive divergence (CD-k)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch


@dataclass(frozen=True)
class RBMConfig:
    """How to train one RBM layer."""

    n_hidden: int  # hidden units: the layer's output size
    hidden: Literal["binary", "relu"] = "binary"  # relu: noisy rectified units (Nair & Hinton, 2010)
    cd_steps: int = 1  # k of CD-k
    epochs: int = 20  # passes over the training windows
    batch_size: int = 128  # windows per gradient step
    lr: float = 0.005  # learning rate of the contrastive-divergence step
    momentum: float = 0.9  # of the gradient steps
    weight_decay: float = 1e-4  # L2 pull of the weights towards 0
    sparsity_target: float = 0.1  # mean hidden activation to aim for; 0 turns it off
    sparsity_cost: float = 0.05  # weight of the pull towards sparsity_target


class RBM:
    """W (H, V), hidden bias (H,), visible bias (V,); visible units are Gaussian with unit variance."""

    def __init__(self, n_visible: int, cfg: RBMConfig, seed: int = 0) -> None:
        """`seed`: the initial weights, the batches' order and the Gibbs samples (plbm-train: from --encoder.seed,
        which owns it: one layer's seed and the next's)."""
        self.cfg = cfg
        g = torch.Generator().manual_seed(seed)
        self.generator = g
        self.w = torch.randn(cfg.n_hidden, n_visible, generator=g) * 0.01
        self.b_h = torch.zeros(cfg.n_hidden)
        self.b_v = torch.zeros(n_visible)

    def hidden_mean(self, v: torch.Tensor) -> torch.Tensor:
        """E[h | v] (B, H)."""
        x = v @ self.w.T + self.b_h
        return torch.sigmoid(x) if self.cfg.hidden == "binary" else torch.relu(x)

    def sample_hidden(self, v: torch.Tensor) -> torch.Tensor:
        """A sample of h | v (B, H)."""
        x = v @ self.w.T + self.b_h
        if self.cfg.hidden == "binary":
            p = torch.sigmoid(x)
            return (torch.rand(p.shape, generator=self.generator) < p).float()
        noise = torch.randn(x.shape, generator=self.generator) * torch.sigmoid(x).sqrt()
        return torch.relu(x + noise)

    def visible_mean(self, h: torch.Tensor) -> torch.Tensor:
        """E[v | h] (B, V): the reconstruction."""
        return h @ self.w + self.b_v

    def reconstruct(self, v: torch.Tensor) -> torch.Tensor:
        """One deterministic up-down pass."""
        return self.visible_mean(self.hidden_mean(v))

    def fit(self, data: np.ndarray, progress: Callable[[int, float], None] | None = None) -> list[float]:
        """Train by CD-k on rows of `data` (N, V); returns the reconstruction error per epoch."""
        cfg = self.cfg
        x = torch.as_tensor(data, dtype=torch.float32)
        vel_w, vel_h, vel_v = torch.zeros_like(self.w), torch.zeros_like(self.b_h), torch.zeros_like(self.b_v)
        errors = []
        for epoch in range(cfg.epochs):
            perm = torch.randperm(len(x), generator=self.generator)
            total = 0.0
            for start in range(0, len(x), cfg.batch_size):
                v0 = x[perm[start : start + cfg.batch_size]]
                h0 = self.hidden_mean(v0)
                hk = self.sample_hidden(v0)
                vk = v0
                for _ in range(cfg.cd_steps):
                    vk = self.visible_mean(hk)  # mean-field visible reconstruction
                    hk_mean = self.hidden_mean(vk)
                    hk = self.sample_hidden(vk)
                n = len(v0)
                grad_w = (h0.T @ v0 - hk_mean.T @ vk) / n - cfg.weight_decay * self.w
                grad_h = (h0 - hk_mean).mean(0)
                grad_v = (v0 - vk).mean(0)
                if cfg.sparsity_target > 0:
                    q = h0.mean(0)
                    grad_h -= cfg.sparsity_cost * (q - cfg.sparsity_target)
                vel_w = cfg.momentum * vel_w + cfg.lr * grad_w
                vel_h = cfg.momentum * vel_h + cfg.lr * grad_h
                vel_v = cfg.momentum * vel_v + cfg.lr * grad_v
                self.w += vel_w
                self.b_h += vel_h
                self.b_v += vel_v
                total += float(((v0 - vk) ** 2).mean()) * n
            errors.append(total / len(x))
            if progress is not None:
                progress(epoch, errors[-1])
        return errors

    def numpy(self) -> tuple[np.ndarray, np.ndarray]:
        """(W, hidden bias) as float64 arrays."""
        return self.w.double().numpy().copy(), self.b_h.double().numpy().copy()
