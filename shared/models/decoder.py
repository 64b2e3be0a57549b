"""The PLBM decoder (eq. 5-13): an LSTM with generalized logistic activations, an output layer and the
normalization layer that puts each limb vector back on the unit sphere.

Inference is numpy: a stateful step (batch 1) for the robot's tick, and a batched rollout (M candidates x H frames
from a copied state) for the collision search. Training is in `fit_decoder.py` (torch, the same equations).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shared.features import NUM_FEATURES, Standardizer
from shared.models.checkpoint import load_npz, resolve, save_npz
from shared.models.rollout_kernel import rollout_step

KIND = "plbm-decoder"
VERSION = 1


@dataclass(frozen=True)
class DecoderConfig:
    """Sizes and activation ranges of the decoder."""

    n_pose: int = NUM_FEATURES  # 18 standardized limb values
    n_style: int = 30  # length of z
    context_frames: int = 5  # p: previous poses fed back
    hidden: int = 128  # N_gate: LSTM cells
    alpha_in: float = 1.0  # eq. (6): the cell input ranges over [-alpha_in, alpha_in]
    alpha_cell: float = 1.0  # eq. (9)
    alpha_out: float = 4.0  # eq. (10): standardized poses range over [-alpha_out, alpha_out]
    residual: bool = False  # anchored decoders: eq. (10) gives a correction to the constant-velocity extrapolation
    # of the context (2 y[t-1] - y[t-2]), a prior that is right over short gaps; the paper's decoder has none

    @property
    def n_input(self) -> int:
        """Length of x in eq. (5): p poses, z, previous cell output."""
        return self.context_frames * self.n_pose + self.n_style + self.hidden


@dataclass
class DecoderState:
    """What the decoder carries between ticks: the last p standardized poses and the LSTM state; batch-first."""

    context: np.ndarray  # (B, p, 18)
    h: np.ndarray  # (B, H) cell output y_cell
    s: np.ndarray  # (B, H) internal state s_cell

    def copy(self) -> DecoderState:
        """An independent copy."""
        return DecoderState(self.context.copy(), self.h.copy(), self.s.copy())


@dataclass
class Decoder:
    """Trained decoder weights and the pose statistics of eq. (11) and (27)."""

    config: DecoderConfig
    pose_std: Standardizer
    w_gates: np.ndarray  # (4H, n_input): rows [input, input gate, forget gate, output gate]
    b_gates: np.ndarray  # (4H,)
    w_out: np.ndarray  # (18, H)
    b_out: np.ndarray  # (18,)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c = self.config
        assert self.w_gates.shape == (4 * c.hidden, c.n_input), f"w_gates {self.w_gates.shape}"
        assert self.w_out.shape == (c.n_pose, c.hidden), f"w_out {self.w_out.shape}"
        # split once so the hot path does no slicing; inference runs in float32 (twice the BLAS speed of float64).
        # The form every frame runs in: [context | h] @ W feeds one GEMM, and every logistic is a tanh of half its
        # argument (sigma(a) = (1 + tanh(a / 2)) / 2), so the halves are folded into the weights; the frame carries
        # g = 2 h / alpha_cell (a multiply less a frame), whose scale W_h and W_out absorb
        p18 = c.context_frames * c.n_pose
        f32 = np.float32
        w_ctx = self.w_gates[:, :p18].T  # (p*18, 4H)
        self._w_z = np.ascontiguousarray(self.w_gates[:, p18 : p18 + c.n_style].T, dtype=f32)  # (Nz, 4H)
        w_h = self.w_gates[:, p18 + c.n_style :].T  # (H, 4H)
        self._b_gates = self.b_gates.astype(f32)
        hs = 0.5 * c.alpha_cell
        self._w_xh_half = np.ascontiguousarray(0.5 * np.vstack([w_ctx, hs * w_h]), dtype=f32)  # (p*18 + H, 4H)
        self._w_out_half_t = np.ascontiguousarray((0.5 * hs) * self.w_out, dtype=f32)  # (18, H)
        self._b_out_half = (0.5 * self.b_out).astype(f32)
        self._mean = self.pose_std.mean.astype(f32)
        self._std = self.pose_std.std.astype(f32)
        self._inv_std = (1.0 / self._std).astype(f32)

    # the equations (eq. 5-13: `rollout_kernel.rollout_step` runs them a frame, `_frames` below) ----------------
    def style_term(self, z: np.ndarray) -> np.ndarray:
        """z's contribution to the gate pre-activations, with the gate biases: (B, Nz) -> (B, 4H)."""
        return z.astype(np.float32, copy=False) @ self._w_z + self._b_gates

    # the APIs the robot uses -------------------------------------------------------------------------------------
    def init_state(self, context: np.ndarray) -> DecoderState:
        """A fresh batch-1 state whose boundary condition is p standardized poses (p, 18) (or one pose (18,))."""
        c = self.config
        ctx = np.broadcast_to(np.asarray(context, dtype=np.float32).reshape(-1, c.n_pose)[-c.context_frames :],
                              (c.context_frames, c.n_pose))
        zeros = np.zeros((1, c.hidden), dtype=np.float32)
        return DecoderState(ctx[None].copy(), zeros, zeros.copy())

    def step(self, state: DecoderState, z: np.ndarray) -> np.ndarray:
        """One tick, batch 1: style z (Nz,) -> the next standardized pose (18,); `state` advances."""
        c = self.config
        p18 = c.context_frames * c.n_pose
        x, s_half = self._pack(state)
        pose = self._frames(x, s_half, np.asarray(z, dtype=np.float32).reshape(1, -1), 1, None, False)[0, 0]
        state.context = x[:, :p18].reshape(1, c.context_frames, c.n_pose).copy()
        state.h = x[:, p18:] * np.float32(0.5 * c.alpha_cell)
        state.s = 2.0 * s_half
        return pose.astype(np.float64)

    def anchor(self, state: DecoderState, pose: np.ndarray) -> None:
        """Re-anchor a batch-1 state on a received standardized pose (18,): it replaces the newest context pose."""
        state.context[0, -1] = np.asarray(pose, dtype=np.float32)

    def rollout(self, state: DecoderState, z: np.ndarray, horizon: int,
                glide: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        """Project `horizon` frames ahead for M styles from a copy of a batch-1 state: (M, Nz) -> (M, horizon, 18).

        z may also be (M, horizon, Nz), a style per frame. With `glide` = (z0, a), the style fed at frame k is
        z0 + (1 - (1 - a)^(k+1)) (z - z0): the exponential approach the robot's style low-pass makes from its current
        style z0 (the style term is affine in z, so this costs one blend per frame). `state` is not changed.
        """
        x, s_half = self._pack(state)
        same_start = len(x) == 1
        if same_start:  # every candidate starts from the one state
            x, s_half = np.repeat(x, len(z), 0), np.repeat(s_half, len(z), 0)
        return self._frames(x, s_half, np.asarray(z, dtype=np.float32), horizon, glide, same_start).astype(np.float64)

    def _pack(self, st: DecoderState) -> tuple[np.ndarray, np.ndarray]:
        """A state as the frames run it: x (B, p*18 + H) = [context | g = 2 h / alpha_cell], and s / 2 (B, H)."""
        c = self.config
        b, p18 = st.context.shape[0], c.context_frames * c.n_pose
        x = np.empty((b, p18 + c.hidden), dtype=np.float32)
        x[:, :p18] = st.context.reshape(b, p18)
        x[:, p18:] = st.h / (0.5 * c.alpha_cell)
        return x, np.ascontiguousarray(0.5 * st.s, dtype=np.float32)

    def _frames(self, x: np.ndarray, s_half: np.ndarray, z: np.ndarray, horizon: int,
                glide: tuple[np.ndarray, float] | None, same_start: bool) -> np.ndarray:
        """Run `horizon` frames from (x, s_half), both advanced in place: the new standardized poses (B, horizon, 18),
        float32. z: (B, Nz) or (B, horizon, Nz); `same_start`: every row starts from one state (one GEMM row first)."""
        c = self.config
        f32 = np.float32
        m, n, hdim = x.shape[0], c.n_pose, c.hidden
        t = np.empty((m, 4 * hdim), dtype=f32)  # (M, 4H): [context | g] @ W / 2
        out = np.empty((m, horizon, n), dtype=f32)
        pre = np.empty((m, n), dtype=f32)  # the kernel's scratch: the output layer's pre-activations
        # the style's half gate term a frame is z_a + w z_b: constant (w = 0), per frame, or the glide from z0
        z_a = z_b = 0.5 * self.style_term(z if z.ndim == 2 else z[:, 0])
        if glide is not None and z.ndim == 2:
            z_a = 0.5 * self.style_term(np.asarray(glide[0], dtype=f32).reshape(1, -1))
            z_b = z_b - z_a
        in_scale, alpha_out = f32(0.25 * c.alpha_in), f32(c.alpha_out)
        now, then = x, np.empty_like(x)  # a frame reads one buffer and writes the next frame's input to the other
        for k in range(horizon):
            if k == 0 and same_start:
                t[:] = now[:1] @ self._w_xh_half  # every candidate starts from the one state: one row of the GEMM
            else:
                np.matmul(now, self._w_xh_half, out=t)
            w = f32(0.0)
            if z.ndim == 3 and k > 0:
                z_a = z_b = 0.5 * self.style_term(z[:, k])
            elif glide is not None and z.ndim == 2:
                w = f32(1.0 - (1.0 - glide[1]) ** (k + 1))
            rollout_step(t, z_a, z_b, w, s_half, now, then, self._w_out_half_t, self._b_out_half, in_scale, alpha_out,
                         c.residual, self._mean, self._std, self._inv_std, out, k, pre)
            now, then = then, now
        if now is not x:
            x[:] = now
        return out

    def decode(self, styles: np.ndarray, context: np.ndarray) -> np.ndarray:
        """Free-running decode of a style per frame (T, Nz) from a boundary condition (p, 18): (T, 18) standardized."""
        return self.rollout(self.init_state(context), styles[None], len(styles))[0]

    # checkpoints -------------------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the decoder to a .npz checkpoint."""
        header = {"kind": KIND, "version": VERSION, "config": asdict(self.config), "meta": self.meta,
                  "pose_std": self.pose_std.to_dict()}
        arrays = {"w_gates": self.w_gates, "b_gates": self.b_gates, "w_out": self.w_out, "b_out": self.b_out}
        return save_npz(path, header, arrays)

    @classmethod
    def from_checkpoint(cls, name_or_path: str | Path) -> Decoder:
        """Load a shipped decoder by name or from a path."""
        header, arrays = load_npz(resolve(name_or_path, ".decoder.npz"), KIND)
        return cls(DecoderConfig(**header["config"]), Standardizer.from_dict(header["pose_std"]),
                   **{k: arrays[k].astype(np.float64) for k in ("w_gates", "b_gates", "w_out", "b_out")},
                   meta=header.get("meta", {}))
