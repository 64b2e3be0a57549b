"""Training the decoder (§3.3.1, §3.5): free-running rollouts from p frames of boundary condition and the styles,
scored by the DTW-aligned MSE of eq. (29). The network is the numpy `Decoder`'s equations in torch."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from shared.errors import ConfigError
from shared.features import Standardizer
from shared.metrics import mse_dtw
from shared.models.decoder import Decoder, DecoderConfig


@dataclass(frozen=True)
class DecoderTrainConfig:
    """Decoder training schedule."""

    decoder: DecoderConfig = DecoderConfig()
    steps: int = 4000  # optimizer steps
    batch_size: int = 32  # sequences per step
    rollout_frames: tuple[int, int] = (20, 120)  # free-running length, growing from the first to the second
    lr: float = 3e-3  # Adam's learning rate at the start
    lr_final_frac: float = 0.1  # cosine decay to this fraction of lr
    band_frames: int = 25  # Sakoe-Chiba band of the DTW alignment (T)
    raw_mse_weight: float = 0.0  # unaligned MSE on top (0: the paper's eq. 29 alone; more damps the motion)
    wrong_context_prob: float = 0.25  # start some rollouts from another clip's poses: learn to settle into a style
    hold_style_prob: float = 0.7  # rollouts whose styles arrive over a lossy link (last style held): signal D
    jerk_weight: float = 0.0  # weight of the output's mean |third difference| (eq. 31) added to the loss
    mode: Literal["style", "anchored"] = "style"  # anchored: rollouts whose context takes the received poses
    lost_mse_weight: float = 1.0  # anchored: raw MSE on the lost frames (the continuation the robot commands)
    anchored_dtw_weight: float = 1.0  # anchored: weight of the DTW-aligned MSE of the commanded sequence
    anchor_noise_std: float = 0.15  # anchored: the received poses carry tracker noise up to this std (standardized)
    grad_clip: float = 1.0  # the gradient's norm is clipped to this
    threads: int = 2  # torch's CPU threads while training
    seed: int = 0  # the initial weights, the batches and the loss masks

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1 or self.threads < 1:
            raise ConfigError("--decoder.steps, --decoder.batch-size and --decoder.threads must be at least 1")
        lo, hi = self.rollout_frames
        if not 1 <= lo <= hi:
            raise ConfigError(f"--decoder.rollout-frames must be two lengths 1 <= first <= second, got {lo} {hi}")
        if not (self.lr > 0 and 0 < self.lr_final_frac <= 1):
            raise ConfigError("--decoder.lr must be positive and --decoder.lr-final-frac in (0, 1]")
        probs = ("wrong_context_prob", "hold_style_prob")
        for name in probs:
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"--decoder.{name.replace('_', '-')} must lie in [0, 1], got {getattr(self, name)}")


class DecoderNet(nn.Module):
    """Eq. (5)-(13) in torch, batch-first; `export` gives the numpy `Decoder`."""

    mean: torch.Tensor  # buffers: the pose statistics of eq. (11) and (27)
    std: torch.Tensor

    def __init__(self, cfg: DecoderConfig, pose_std: Standardizer) -> None:
        super().__init__()
        self.cfg = cfg
        self.pose_std = pose_std
        self.gates = nn.Linear(cfg.n_input, 4 * cfg.hidden)
        self.out = nn.Linear(cfg.hidden, cfg.n_pose)
        with torch.no_grad():
            self.gates.bias[2 * cfg.hidden : 3 * cfg.hidden].fill_(1.0)  # forget gates start open
            if cfg.residual:  # start as the constant-velocity extrapolation itself: the correction starts at zero
                self.out.weight.zero_()
                self.out.bias.zero_()
        self.register_buffer("mean", torch.as_tensor(pose_std.mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(pose_std.std, dtype=torch.float32))

    def normalize(self, y: torch.Tensor) -> torch.Tensor:
        """Eq. (11)-(12) then (27): (B, 18) -> (B, 18)."""
        v = (y * self.std + self.mean).view(-1, 6, 3)
        v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        return (v.reshape(-1, 18) - self.mean) / self.std

    def forward(self, context: torch.Tensor, z: torch.Tensor, anchors: torch.Tensor | None = None,
                received: torch.Tensor | None = None) -> torch.Tensor:
        """Run from context (B, p, 18) with styles (B, L, Nz): the decoder's poses (B, L, 18).

        Free-running, or anchored: where received (B, L) is true, the received pose anchors[:, t] replaces the
        decoder's own in the context (the robot's `anchored` mode).
        """
        c = self.cfg
        b, length, _ = z.shape
        h = z.new_zeros(b, c.hidden)
        s = z.new_zeros(b, c.hidden)
        ctx = context
        outs = []
        for t in range(length):
            pre = self.gates(torch.cat([ctx.reshape(b, -1), z[:, t], h], dim=1))  # (B, 4H)
            y_in = c.alpha_in * (2 * torch.sigmoid(pre[:, : c.hidden]) - 1)  # eq. (6)
            g = torch.sigmoid(pre[:, c.hidden :])  # eq. (7)
            s = y_in * g[:, : c.hidden] + g[:, c.hidden : 2 * c.hidden] * s  # eq. (8)
            h = g[:, 2 * c.hidden :] * c.alpha_cell * (2 * torch.sigmoid(s) - 1)  # eq. (9)
            y = c.alpha_out * (2 * torch.sigmoid(self.out(h)) - 1)  # eq. (10)
            if c.residual:
                y = y + 2 * ctx[:, -1] - ctx[:, -2]
            pose = self.normalize(y)
            outs.append(pose)
            fed = pose if anchors is None or received is None else torch.where(received[:, t, None], anchors[:, t],
                                                                              pose)
            ctx = torch.cat([ctx[:, 1:], fed[:, None]], dim=1)
        return torch.stack(outs, dim=1)

    def export(self, meta: dict[str, Any] | None = None) -> Decoder:
        """The numpy decoder with these weights."""
        def arr(t: torch.Tensor) -> np.ndarray:
            return t.detach().double().numpy().copy()

        return Decoder(self.cfg, self.pose_std, arr(self.gates.weight), arr(self.gates.bias), arr(self.out.weight),
                       arr(self.out.bias), meta=dict(meta or {}))


def dtw_aligned_loss(pred: torch.Tensor, truth: torch.Tensor, band_frames: int) -> torch.Tensor:
    """Eq. (29): MSE along each sequence's DTW path (found without gradient), averaged over the batch."""
    from dtaidistance import dtw

    p_np = pred.detach().double().numpy()
    t_np = truth.detach().double().numpy()
    bi, pi, ti = [], [], []
    for k in range(len(p_np)):
        path = np.asarray(dtw.warping_path(p_np[k], t_np[k], use_ndim=True, use_c=True, window=band_frames))
        bi.append(np.full(len(path), k))
        pi.append(path[:, 0])
        ti.append(path[:, 1])
    b, i, j = (torch.as_tensor(np.concatenate(a)) for a in (bi, pi, ti))
    return ((pred[b, i] - truth[b, j]) ** 2).mean()


@dataclass
class Sequences:
    """Training material: standardized poses and the encoder's styles, frame-aligned, per take."""

    poses: list[np.ndarray]  # each (T, 18), standardized
    styles: list[np.ndarray]  # each (T, Nz)

    def sample(self, rng: np.random.Generator, batch: int, p: int, length: int, wrong_prob: float,
               hold_prob: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Random windows: context (B, p, 18), styles (B, L, Nz), truth (B, L, 18).

        With `hold_prob` a window's styles come through a Bernoulli link with a random P(connect) in [0, 1], the last
        received style filling each loss, so the decoder learns to carry a gesture on from a held style.
        """
        ok = [k for k, s in enumerate(self.poses) if len(s) > p + length]
        assert ok, f"no take is longer than {p + length} frames"
        ctx, zs, truth = [], [], []
        for _ in range(batch):
            k = int(rng.choice(ok))
            t0 = int(rng.integers(0, len(self.poses[k]) - p - length))
            ctx.append(self.poses[k][t0 : t0 + p])
            if rng.random() < wrong_prob:  # a wrong initial condition: poses from elsewhere
                k2 = int(rng.choice(ok))
                t2 = int(rng.integers(0, len(self.poses[k2]) - p))
                ctx[-1] = self.poses[k2][t2 : t2 + p]
            z = self.styles[k][t0 + p : t0 + p + length]
            if rng.random() < hold_prob:
                received = rng.random(length) < rng.uniform(0.0, 1.0)
                received[0] = True
                z = z[np.maximum.accumulate(np.where(received, np.arange(length), 0))]
            zs.append(z)
            truth.append(self.poses[k][t0 + p : t0 + p + length])
        return np.stack(ctx), np.stack(zs), np.stack(truth)


def reception(rng: np.random.Generator, length: int) -> np.ndarray:
    """A random reception mask (L,): Bernoulli at a random P(connect), or Gilbert-Elliott bursts of random length."""
    if rng.random() < 0.5:
        received = rng.random(length) < rng.uniform(0.1, 0.95)
    else:
        burst = rng.uniform(2.0, 30.0)  # mean lost run [frames]
        loss = rng.uniform(0.1, 0.8)
        p_exit = 1.0 / burst
        p_enter = p_exit * loss / max(1.0 - loss, 1e-6)
        received = np.empty(length, dtype=bool)
        state = True
        for t in range(length):
            state = (rng.random() >= p_enter) if state else (rng.random() < p_exit)
            received[t] = state
    received[0] = True
    return received


def sample_anchored(data: Sequences, rng: np.random.Generator, batch: int, p: int, length: int, noise_std: float
                    ) -> tuple[np.ndarray, ...]:
    """Windows for the anchored regime: noisy context (B, p, 18), held styles (B, L, Nz), clean truth (B, L, 18),
    noisy received poses (B, L, 18) and the reception mask (B, L)."""
    ctx, zs, truth = data.sample(rng, batch, p, length, 0.0)
    received = np.stack([reception(rng, length) for _ in range(batch)])
    held = np.maximum.accumulate(np.where(received, np.arange(length), 0), axis=1)
    zs = np.take_along_axis(zs, held[..., None], axis=1)  # the last received style fills each loss
    sigma = rng.uniform(0.0, noise_std, size=(batch, 1, 1))  # a sensor per window: clean mocap to a Kinect
    anchors = truth + sigma * rng.standard_normal(truth.shape)
    ctx = ctx + sigma * rng.standard_normal(ctx.shape)
    return ctx, zs, truth, anchors, received


def validate_anchored(dec: Decoder, data: Sequences, p: int, length: int, n: int, noise_std: float, seed: int = 123
                      ) -> dict[str, float]:
    """Raw MSE on the lost frames of anchored rollouts over fixed windows and masks, and a hold's on the same."""
    rng = np.random.default_rng(seed)
    ctx, zs, truth, anchors, received = sample_anchored(data, rng, n, p, length, noise_std)
    errs, holds = [], []
    for k in range(n):
        st = dec.init_state(ctx[k])
        pred = np.empty_like(truth[k])
        last = ctx[k][-1]
        hold = np.empty_like(truth[k])
        for t in range(length):
            pred[t] = dec.step(st, zs[k, t])
            if received[k, t]:
                dec.anchor(st, anchors[k, t])
                last = anchors[k, t]
            hold[t] = last
        lost = ~received[k]
        if lost.any():
            errs.append(float(np.mean((pred[lost] - truth[k][lost]) ** 2)))
            holds.append(float(np.mean((hold[lost] - truth[k][lost]) ** 2)))
    return {"mse_lost": float(np.mean(errs)), "mse_lost_hold": float(np.mean(holds))}


def validate(dec: Decoder, data: Sequences, p: int, length: int, n: int, band_frames: int, seed: int = 123
             ) -> dict[str, float]:
    """Free-running DTW-MSE on fixed validation windows, and the same for the mean pose (the trivial predictor)."""
    rng = np.random.default_rng(seed)
    ctx, zs, truth = data.sample(rng, n, p, length, 0.0)
    errs, base = [], []
    for k in range(n):
        pred = dec.rollout(dec.init_state(ctx[k]), zs[k][None], length)[0]
        errs.append(mse_dtw(pred, truth[k], band_frames))
        base.append(mse_dtw(np.zeros_like(truth[k]), truth[k], band_frames))
    return {"mse_dtw": float(np.mean(errs)), "mse_dtw_mean_pose": float(np.mean(base))}


def fit_decoder(train: Sequences, val: Sequences, pose_std: Standardizer, cfg: DecoderTrainConfig,
                progress: Callable[[int, float, dict[str, float] | None], None] | None = None,
                meta: dict[str, Any] | None = None) -> tuple[Decoder, list[dict[str, float]]]:
    """Train the decoder; returns it and the learning curve (loss per step, validation every 10%)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    dcfg = replace(cfg.decoder, n_style=train.styles[0].shape[1],
                   residual=cfg.decoder.residual or cfg.mode == "anchored")
    net = DecoderNet(dcfg, pose_std)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.steps, eta_min=cfg.lr * cfg.lr_final_frac)
    p = dcfg.context_frames
    curve: list[dict[str, float]] = []
    lo, hi = cfg.rollout_frames
    for step in range(cfg.steps):
        length = int(lo + (hi - lo) * min(1.0, 2.0 * step / cfg.steps))  # reach the full length halfway
        if cfg.mode == "anchored":
            ctx, zs, truth, anchors, rec = (torch.as_tensor(a) for a in sample_anchored(
                train, rng, cfg.batch_size, p, length, cfg.anchor_noise_std))
            ctx, zs, truth, anchors = ctx.float(), zs.float(), truth.float(), anchors.float()
            pred = net(ctx, zs, anchors, rec)
            lost = (~rec).float()[..., None]
            command = torch.where(rec[..., None], anchors, pred)  # what the robot plays: received, else predicted
            loss = cfg.lost_mse_weight * (((pred - truth) ** 2) * lost).sum() / (lost.sum() * 18).clamp_min(1.0)
            if cfg.anchored_dtw_weight > 0:
                loss = loss + cfg.anchored_dtw_weight * dtw_aligned_loss(command, truth, cfg.band_frames)
            out = command
        else:
            ctx, zs, truth = (torch.as_tensor(a, dtype=torch.float32)
                              for a in train.sample(rng, cfg.batch_size, p, length, cfg.wrong_context_prob,
                                                    cfg.hold_style_prob))
            pred = net(ctx, zs)
            loss = dtw_aligned_loss(pred, truth, cfg.band_frames)
            out = pred
        if cfg.raw_mse_weight > 0:
            loss = loss + cfg.raw_mse_weight * ((pred - truth) ** 2).mean()
        if cfg.jerk_weight > 0 and out.shape[1] > 3:
            third = out[:, 3:] - 3 * out[:, 2:-1] + 3 * out[:, 1:-2] - out[:, :-3]
            loss = loss + cfg.jerk_weight * third.abs().mean()
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
        opt.step()
        sched.step()
        row: dict[str, float] = {"step": step, "loss": float(loss.detach()), "rollout_frames": length}
        val_row = None
        if (step + 1) % max(cfg.steps // 10, 1) == 0 or step == cfg.steps - 1:
            val_row = (validate_anchored(net.export(), val, p, hi, 24, cfg.anchor_noise_std)
                       if cfg.mode == "anchored" else validate(net.export(), val, p, hi, 24, cfg.band_frames))
            row.update({f"val_{k}": v for k, v in val_row.items()})
        curve.append(row)
        if progress is not None:
            progress(step, float(loss.detach()), val_row)
    return net.export(meta), curve
