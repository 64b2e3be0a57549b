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


def glogistic(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The generalized logistic of eq. (7): lo + (hi - lo) / (1 + exp(-x))."""
    return lo + (hi - lo) / (1.0 + np.exp(-np.clip(x, -60.0, 60.0)))


@dataclass
class DecoderState:
    """What the decoder carries between ticks: the last p standardized poses and the LSTM state; batch-first."""

    context: np.ndarray  # (B, p, 18)
    h: np.ndarray  # (B, H) cell output y_cell
    s: np.ndarray  # (B, H) internal state s_cell

    def copy(self) -> DecoderState:
        """An independent copy."""
        return DecoderState(self.context.copy(), self.h.copy(), self.s.copy())

    def repeat(self, m: int) -> DecoderState:
        """The state of batch 1 repeated m times (for candidate rollouts)."""
        assert self.context.shape[0] == 1, "repeat a batch-1 state"
        return DecoderState(np.repeat(self.context, m, 0), np.repeat(self.h, m, 0), np.repeat(self.s, m, 0))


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
        # split once so the hot path does no slicing; inference runs in float32 (twice the BLAS speed of float64)
        p18 = c.context_frames * c.n_pose
        f32 = np.float32
        self._w_ctx = np.ascontiguousarray(self.w_gates[:, :p18].T, dtype=f32)  # (p*18, 4H)
        self._w_z = np.ascontiguousarray(self.w_gates[:, p18 : p18 + c.n_style].T, dtype=f32)  # (Nz, 4H)
        self._w_h = np.ascontiguousarray(self.w_gates[:, p18 + c.n_style :].T, dtype=f32)  # (H, 4H)
        # the rollout's form: [context | h] @ W feeds one GEMM a step, and every logistic is a tanh of half its
        # argument (sigma(a) = (1 + tanh(a / 2)) / 2), so the halves are folded into the weights
        self._b_gates = self.b_gates.astype(f32)
        self._w_out_t = np.ascontiguousarray(self.w_out.T, dtype=f32)  # (H, 18)
        self._b_out = self.b_out.astype(f32)
        # the rollout also carries g = 2 h / alpha_cell (a multiply less a step): W_h and W_out absorb the scale
        hs = f32(0.5 * c.alpha_cell)
        self._w_xh_half = np.ascontiguousarray(0.5 * np.vstack([self._w_ctx, hs * self._w_h]))  # (p*18 + H, 4H)
        self._w_out_half = (0.5 * hs) * self._w_out_t
        self._b_out_half = 0.5 * self._b_out
        self._mean = self.pose_std.mean.astype(f32)
        self._std = self.pose_std.std.astype(f32)
        self._inv_std = (1.0 / self._std).astype(f32)

    # the equations ----------------------------------------------------------------------------------------------
    def normalize(self, y_hat: np.ndarray) -> np.ndarray:
        """Eq. (11)-(12) and back through (27): standardized (..., 18) -> unit limb vectors, standardized again."""
        v = (y_hat * self._std + self._mean).reshape(*y_hat.shape[:-1], 6, 3)
        v = v / np.maximum(np.sqrt(np.einsum("...k,...k->...", v, v))[..., None], 1e-9)
        return (v.reshape(y_hat.shape) - self._mean) / self._std

    def cell(self, state: DecoderState, z: np.ndarray, z_term: np.ndarray | None = None) -> np.ndarray:
        """One step of eq. (5)-(13) for a batch: advances `state` in place, returns the new poses (B, 18).

        `z_term` is z's contribution to the gates (z @ W_z + b), when the caller has it already (a rollout with a
        constant style per candidate computes it once).
        """
        c = self.config
        b = state.context.shape[0]
        if z_term is None:
            z_term = self.style_term(z)
        pre = state.context.reshape(b, -1) @ self._w_ctx
        pre += state.h @ self._w_h
        pre += z_term
        hdim = c.hidden
        # one logistic over the input and the three gates, in place (exp may overflow to inf: the logistic is then 0)
        with np.errstate(over="ignore"):
            np.negative(pre, out=pre)
            np.exp(pre, out=pre)
        pre += 1.0
        np.reciprocal(pre, out=pre)  # sigma_[0,1] of every pre-activation
        y_in = (2.0 * c.alpha_in) * pre[:, :hdim] - c.alpha_in  # eq. (6): sigma_[-a, a] = -a + 2a sigma_[0,1]
        g_in, g_for, g_out = pre[:, hdim : 2 * hdim], pre[:, 2 * hdim : 3 * hdim], pre[:, 3 * hdim :]  # eq. (7)
        state.s = y_in * g_in + g_for * state.s  # eq. (8)
        state.h = g_out * glogistic(state.s, -c.alpha_cell, c.alpha_cell)  # eq. (9)
        y_out = glogistic(state.h @ self._w_out_t + self._b_out, -c.alpha_out, c.alpha_out)  # eq. (10)
        if c.residual:
            y_out += 2.0 * state.context[:, -1] - state.context[:, -2]
        pose = self.normalize(y_out)  # eq. (11)-(12), then (27)
        state.context = np.concatenate([state.context[:, 1:], pose[:, None]], axis=1)
        return pose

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
        return self.cell(state, np.asarray(z, dtype=np.float32).reshape(1, -1))[0].astype(np.float64)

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
        c = self.config
        z = np.asarray(z, dtype=np.float32)
        m, n, hdim = z.shape[0], c.n_pose, c.hidden
        p18 = c.context_frames * n
        st = state.repeat(m) if state.context.shape[0] == 1 else state
        # the equations of `cell`, with every buffer allocated once and the logistics as tanh (see __post_init__)
        x = np.empty((m, p18 + hdim), dtype=np.float32)  # (M, p*18 + H): the context, then g = 2 h / alpha_cell
        x[:, :p18] = st.context.reshape(m, p18)
        x[:, p18:] = st.h / (0.5 * c.alpha_cell)
        s_half = 0.5 * st.s.astype(np.float32)  # (M, H): s / 2, the argument of eq. (9)'s tanh
        t = np.empty((m, 4 * hdim), dtype=np.float32)  # (M, 4H): tanh(a / 2) of every pre-activation a
        u = np.empty((m, hdim), dtype=np.float32)
        out = np.empty((m, horizon, n))
        half_z = 0.5 * self.style_term(z) if z.ndim == 2 else None
        half_z0, diff, blend = None, None, None
        if glide is not None and half_z is not None:
            half_z0 = 0.5 * self.style_term(np.asarray(glide[0], dtype=np.float32).reshape(1, -1))
            diff = half_z - half_z0
            blend = np.empty_like(half_z)
        in_scale = 0.25 * c.alpha_in  # the gated input, halved with s
        t_in, t_gi, t_gf, t_go = (t[:, k * hdim : (k + 1) * hdim] for k in range(4))
        g = x[:, p18:]
        ctx, last, before = x[:, :p18], x[:, p18 - n : p18], x[:, p18 - 2 * n : p18 - n]
        for k in range(horizon):
            np.matmul(x, self._w_xh_half, out=t)
            if half_z0 is not None and diff is not None and blend is not None:
                w = np.float32(1.0 - (1.0 - glide[1]) ** (k + 1))  # type: ignore[index]
                np.multiply(diff, w, out=blend)
                t += blend
                t += half_z0
            else:
                t += half_z if half_z is not None else 0.5 * self.style_term(z[:, k])
            np.tanh(t, out=t)
            # eq. (6)-(8), halved: s/2 = a_in tanh(a/2) (1 + tanh(a_i/2)) / 4 + (1 + tanh(a_f/2)) / 2 * s/2
            np.add(t_gi, 1.0, out=u)
            u *= t_in
            u *= in_scale
            t_gf += 1.0
            t_gf *= 0.5
            s_half *= t_gf
            s_half += u
            # eq. (9): h = g_out a_cell tanh(s/2), carried as g = tanh(s/2) (1 + tanh(a_o/2)) = 2 h / a_cell
            np.tanh(s_half, out=u)
            t_go += 1.0
            np.multiply(u, t_go, out=g)
            y = np.tanh(g @ self._w_out_half + self._b_out_half)  # eq. (10): a_out tanh(./2)
            y *= c.alpha_out
            if c.residual:
                y += 2.0 * last - before
            # eq. (11)-(12), then (27), in place
            y *= self._std
            y += self._mean
            v = y.reshape(m, 6, 3)
            norm = np.sqrt(np.einsum("ijk,ijk->ij", v, v))
            np.maximum(norm, 1e-9, out=norm)
            v /= norm[..., None]
            y -= self._mean
            y *= self._inv_std
            ctx[:, : p18 - n] = x[:, n:p18].copy()  # the context shifts by one pose
            last[:] = y
            out[:, k] = y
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
