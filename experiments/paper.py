"""What the paper's experiments (§4.2-4.4) share: the test sequences, the signals A-E and baselines, statistics,
box plots and the output files. Every signal comes from the same brain code the live server runs."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from robot_server.brain import Brain, BrainConfig, StyleInput, rest_style
from shared.associator import Associator, AssociatorConfig
from shared.boundary import DEFAULT_BOUNDARY, UNBOUNDED, Box
from shared.data.load import load_clips
from shared.data.scenarios import Scene, expression_set, identity_set
from shared.face_features import face_features
from shared.metrics import jerk_index, mse_dtw, smoothness
from shared.models.bundle import Models
from shared.policies import POLICIES

STATS = ("min", "q1", "median", "q3", "max")


@dataclass
class Sequence:
    """One test sequence with everything the signals need: raw features, styles, faces (when it has them)."""

    name: str
    features: np.ndarray  # (T, 18) raw limb vectors: signal A before standardization
    z_g: np.ndarray  # (T, Nz) the operator's styles, frame by frame
    z_f: np.ndarray | None  # (T, Nf) operator face styles
    z_a: np.ndarray | None  # (T, Nf) audience face styles


def paper_sequences(models: Models, data: list[Path] | None = None, n: int = 15, seconds: float | None = None,
                   seed: int = 0) -> list[Sequence]:
    """The paper's 15 test sequences: the identity and expression sets (8 + 7), or clips from `data` (no faces).

    `seconds` trims each sequence (for reduced runs).
    """
    out = []
    if data:
        for c in load_clips(list(data), fps=30.0)[:n]:
            f = c.features()
            out.append(Sequence(c.name, f, models.gesture_encoder.encode_sequence(f), None, None))
    else:
        n_id = (n + 1) // 2
        scenes: list[Scene] = identity_set(seed=seed + 100, n=n_id) + expression_set(seed=seed + 200, n=n - n_id)
        for s in scenes:
            f = s.gesture.features()
            out.append(Sequence(s.name, f, models.gesture_encoder.encode_sequence(f),
                                models.face_encoder.encode_sequence(face_features(s.face_operator)),
                                models.face_encoder.encode_sequence(face_features(s.face_audience))))
    if seconds is not None:
        k = int(seconds * 30)
        out = [Sequence(s.name, s.features[:k], s.z_g[:k], None if s.z_f is None else s.z_f[:k],
                        None if s.z_a is None else s.z_a[:k]) for s in out]
    return out


def learned_associator(models: Models, seq: Sequence) -> Associator:
    """The associator after learning the whole sequence once (§4.2), the knowledge C recalls from."""
    assert seq.z_f is not None and seq.z_a is not None, "the associator needs faces"
    a = Associator(AssociatorConfig(sizes=(seq.z_f.shape[1], seq.z_a.shape[1], seq.z_g.shape[1])))
    for t in range(len(seq.z_g)):
        a.learn([seq.z_f[t], seq.z_a[t], seq.z_g[t]])
    return a


def brain_signal(models: Models, seq: Sequence, received: np.ndarray, cfg: BrainConfig, associator: Associator |
                 None = None, boundary: Box = DEFAULT_BOUNDARY, **brain_kwargs: Any) -> tuple[np.ndarray, Brain]:
    """Run the live brain over a sequence: frame t arrives when received[t]; returns raw poses (T, 18)."""
    p = models.decoder.config.context_frames
    a = associator or Associator(AssociatorConfig(sizes=(16, 16, seq.z_g.shape[1])))
    brain = Brain(models.decoder, a, boundary, rest_style(models.gesture_encoder), cfg=cfg, **brain_kwargs)
    brain.start(seq.features[:p], seq.z_g[p - 1])
    out = [brain.clamp(seq.features[t])[0] for t in range(p)]  # the boundary condition, inside the boundary too
    for t in range(p, len(seq.features)):
        frame = StyleInput(seq.z_g[t], None if seq.z_f is None else seq.z_f[t]) if received[t] else None
        out.append(brain.tick(frame, None if seq.z_a is None else seq.z_a[t]).pose)
    return np.asarray(out), brain


FOREVER_S = 1e9
SIGNALS = ("A", "B", "C", "D", "E", "extrapolate", "kalman")


def dropout_signals(models: Models, seq: Sequence, received: np.ndarray, associator: Associator | None
                    ) -> dict[str, np.ndarray]:
    """Signals A-E and the pose baselines (raw limb vectors) for one reception mask (DESIGN §5)."""
    base = BrainConfig(learn=False, search=False, hold_s=FOREVER_S, rest_s=FOREVER_S)
    everything = np.ones(len(received), dtype=bool)
    # the dropout experiment has no boundary (the paper's §4.3): the safety clamp must not shape B, C or D
    out = {"A": seq.features, "B": brain_signal(models, seq, everything, base, boundary=UNBOUNDED)[0],
           "D": brain_signal(models, seq, received, base, boundary=UNBOUNDED)[0]}
    if associator is not None:
        recall_now = replace(base, hold_s=0.0)  # every lost frame is filled by the associator's recall
        out["C"] = brain_signal(models, seq, received, recall_now, associator, boundary=UNBOUNDED)[0]
    policies = {"E": "hold", "extrapolate": "extrapolate", "kalman": "kalman"}
    for name, key in policies.items():
        out[name] = POLICIES[key](seq.features[0]).run(seq.features, received)
    return out


def score(signal: np.ndarray, truth: np.ndarray, models: Models, band_frames: int = 25) -> dict[str, float]:
    """DTW-MSE against the truth and the jerk index on standardized signals, LDLJ and SPARC of the wrists."""
    std = models.decoder.pose_std
    s, a = std.apply(signal), std.apply(truth)
    return {"mse_dtw": mse_dtw(s, a, band_frames), "jerk": jerk_index(s), **smoothness(signal, 30.0)}


def five_numbers(values: list[float]) -> dict[str, float]:
    """min, quartiles, median, max."""
    v = np.asarray(values, dtype=np.float64)
    q = np.percentile(v, [0, 25, 50, 75, 100])
    return {k: round(float(x), 6) for k, x in zip(STATS, q, strict=True)}


def write_outputs(out: Path, name: str, result: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Write `<name>.csv` (one row per run) and `<name>.json` (the result, with the paths of every file)."""
    out.mkdir(parents=True, exist_ok=True)
    with (out / f"{name}.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    result["files"] = {**result.get("files", {}), "json": str(out / f"{name}.json"), "csv": str(out / f"{name}.csv")}
    (out / f"{name}.json").write_text(json.dumps(result, indent=2))
    return result
