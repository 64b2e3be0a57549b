"""Encoding and decoding expressive gesture (paper §4.1): free-running reconstruction from styles alone, Fig. 11."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from shared.data.synth_gestures import STYLES, GestureSynth, Segment, Subject
from shared.metrics import jerk_index, lag_frames, mse, mse_dtw
from shared.models.bundle import Models
from shared.models.decoder import Decoder
from shared.models.encoder import Encoder


def reconstruct(features: np.ndarray, models: Models, band_frames: int = 25) -> tuple[np.ndarray, dict[str, float]]:
    """Signal B against truth A for one clip (T, 18) of raw limb vectors.

    Every window is encoded; the robot's brain (the live server's code, without a boundary) starts from the first p
    true frames and then decodes free-running on its own output, driven by the style of each frame. Returns the
    decoded standardized signal (T, 18) and the metrics.
    """
    from experiments.paper import NO_LOSS, Sequence, run_pipeline
    from shared.boundary import UNBOUNDED

    enc, dec = models.gesture_encoder, models.decoder
    truth = dec.pose_std.apply(features)
    z = enc.encode_sequence(features)
    every = np.ones(len(features), dtype=bool)
    run = run_pipeline(models, Sequence("clip", features, z, None, None), every, NO_LOSS, boundary=UNBOUNDED)
    decoded = dec.pose_std.apply(run.poses)
    # scored once the first window is full: before that the style describes a padded window, and the decoder is
    # still settling from its boundary condition (paper Fig. 11c); clips shorter than two windows are scored whole
    k = enc.config.window_frames if len(truth) >= 2 * enc.config.window_frames else 0
    a, b = truth[k:], decoded[k:]
    metrics = {
        "frames": len(truth),
        "mse": mse(b, a),
        "mse_dtw": mse_dtw(b, a, band_frames),
        "lag_frames": lag_frames(b, a, band_frames),
        "mse_mean_pose": mse(np.zeros_like(a), a),
        "mse_dtw_mean_pose": mse_dtw(np.zeros_like(a), a, band_frames),
        "jerk_truth": jerk_index(a),
        "jerk_decoded": jerk_index(b),
    }
    return decoded, metrics


def summarize(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Mean over clips of every numeric metric, plus the ratio of the decoder's DTW-MSE to the mean pose's."""
    keys = [k for k, v in rows[0].items() if isinstance(v, int | float) and k != "frames"]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    mean["mse_dtw_over_mean_pose"] = mean["mse_dtw"] / max(mean["mse_dtw_mean_pose"], 1e-12)
    mean["mse_over_mean_pose"] = mean["mse"] / max(mean["mse_mean_pose"], 1e-12)
    return mean


def transition_clip(styles: tuple[str, str] = ("wave_right", "beat"), seed: int = 0) -> tuple[np.ndarray, int]:
    """Fig. 11b's clip: 6 s of one style, then 6 s of the other; its limb vectors (T, 18) and the switch's frame."""
    clip = GestureSynth(transition_s=0.3).clip([Segment(styles[0], 6.0), Segment(styles[1], 6.0)], Subject(),
                                               np.random.default_rng(seed))
    return clip.features(), int(6.0 * clip.fps)


def anchored_transition_delay(models: Models, styles: tuple[str, str] = ("wave_right", "beat"), seed: int = 0,
                              p_connect: float = 1.0, window_frames: int = 60) -> int | None:
    """The anchored robot's delay at a change of gesture [frames]: the lag of its command behind the truth over the
    `window_frames` after the switch of Fig. 11b's clip, with each frame received with probability `p_connect` (a
    seeded mask; the first frames always arrive). The style mode's motion is decoded from the style, so its delay is
    the style's (`transition_figure`); the anchored mode's command follows the received poses, so its delay is the
    motion's own. None without an anchored decoder."""
    from experiments.paper import ANCHORED, Sequence, run_pipeline
    from shared.boundary import UNBOUNDED

    if models.anchored is None:
        return None
    feats, switch = transition_clip(styles, seed)
    received = np.random.default_rng(seed + 1).random(len(feats)) < p_connect
    received[: models.decoder.config.context_frames] = True
    seq = Sequence("transition", feats, models.gesture_encoder.encode_sequence(feats), None, None)
    run = run_pipeline(models, seq, received, ANCHORED, boundary=UNBOUNDED)
    std = models.anchored.pose_std
    window = slice(switch, switch + window_frames)
    return lag_frames(std.apply(run.poses)[window], std.apply(feats)[window], 25)


def transition_figure(enc: Encoder, path: Path, styles: tuple[str, str] = ("wave_right", "beat"), seed: int = 0
                      ) -> dict[str, float]:
    """Fig. 11b: the layers' outputs over a sequence with two styles, and the encoder's transition delay [frames].

    The delay is the number of frames after the true switch until the style vector is closer to the second style's
    settled mean than to the first's.
    """
    feats, switch = transition_clip(styles, seed)
    x_hat = enc.input_std.apply(feats)
    h1 = enc.spatial(x_hat)
    z = enc.encode_sequence(feats)
    a, b = z[switch - 60 : switch].mean(0), z[-60:].mean(0)
    closer_b = np.linalg.norm(z - b, axis=1) < np.linalg.norm(z - a, axis=1)
    after = np.nonzero(closer_b[switch:])[0]
    delay = int(after[0]) if len(after) else -1
    fig, ax = plt.subplots(3, 1, figsize=(7, 5.5), sharex=True)
    for axis, data, title in ((ax[0], x_hat, "input: standardized limb vectors (18)"),
                              (ax[1], h1, f"h(1): spatial layer ({h1.shape[1]})"),
                              (ax[2], z, f"h(3) = z: pooled convolution features ({z.shape[1]})")):
        axis.imshow(data.T, aspect="auto", cmap="magma", interpolation="nearest", vmin=-2.5, vmax=2.5)
        axis.axvline(switch, color="c", lw=1)
        axis.set_title(title, fontsize=9)
    ax[2].axvline(switch + delay, color="lime", lw=1, ls="--")
    ax[2].set_xlabel(f"frame ({styles[0]} then {styles[1]}; true switch cyan, z switch green: delay {delay} frames)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {"transition_delay_frames": delay}


def style_means(enc: Encoder, seed: int = 0, seconds: float = 8.0) -> dict[str, np.ndarray]:
    """The settled style vector of each synthetic style, and a truth clip of it."""
    rng = np.random.default_rng(seed)
    synth = GestureSynth()
    out = {}
    for s in STYLES:
        feats = synth.clip([Segment(s, seconds)], Subject(), rng).features()
        out[s] = enc.encode_sequence(feats)[enc.config.window_frames :].mean(0)
    return out


def settle(dec: Decoder, z: np.ndarray, context: np.ndarray, frames: int) -> np.ndarray:
    """Decode a constant style from a given boundary condition: (frames, 18) standardized."""
    return dec.decode(np.repeat(z[None], frames, axis=0), context)


def decoded_styles_figure(enc: Encoder, dec: Decoder, path: Path, seed: int = 0) -> dict[str, float]:
    """Fig. 11c: nine styles decoded from their style vectors alone, each from the rest pose; right forearm y, x."""
    means = style_means(enc, seed)
    rest_ctx = dec.pose_std.apply(GestureSynth().clip([Segment("rest", 1.0)], Subject(), np.random.default_rng(seed),
                                                       noisy=False).features())[-dec.config.context_frames :]
    shown = ("wave_right", "wave_both", "beat", "circle", "box", "ball", "zigzag", "point", "shrug")
    fig, ax = plt.subplots(3, 3, figsize=(9, 6), sharex=True)
    for k, s in enumerate(shown):
        out = dec.pose_std.invert(settle(dec, means[s], rest_ctx, 150))
        a = ax[k // 3, k % 3]
        t = np.arange(len(out)) / 30.0
        a.plot(t, out[:, 13], label="right forearm y")
        a.plot(t, out[:, 12], label="right forearm x")
        a.plot(t, out[:, 10], label="right upper arm y", alpha=0.7)
        a.set_title(s, fontsize=9)
        a.set_ylim(-1.05, 1.05)
    ax[0, 0].legend(fontsize=6)
    for a in ax[-1]:
        a.set_xlabel("s (from the rest pose)")
    fig.suptitle("decoded from the style alone (paper Fig. 11c)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {}
