"""How far a gap fill can get on given clips: what the anchored targets of the dropout experiment ask of a predictor,
against what prediction can give.

Two figures. Where the anchored command's jerk sits: in the windows of the third difference that hold a return (a
lost frame followed by a received one), in a gap, or among received frames only. And how well the received poses can
be predicted h ticks ahead: the best on the clips of the constant-velocity Kalman filters of the robot's gap fill,
against a linear predictor of the last `lags` poses fitted by least squares on the same clips (pooled over
every feature and clip, in the standardized units the error is scored in). That fit sees the clips it is scored on,
so no linear predictor of those poses does better there: an upper bound on what such a fill can give, not a method.
Fitted on other clips instead (`fit`), the same predictor shows how much of the bound carries over.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from experiments.dropout import reception_mask
from experiments.paper import ANCHORED, Sequence, run_pipeline, write_outputs
from robot_server.brain import BrainConfig
from shared.boundary import UNBOUNDED
from shared.models.bundle import Models
from shared.policies import ConstantVelocityKalman

KINDS = ("fresh", "gap", "return")


def window_kinds(received: np.ndarray) -> np.ndarray:
    """Per third difference of a signal (T - 3,), what its window of four frames holds: "return" where a lost frame
    is followed by a received one, "fresh" where every frame was received, "gap" otherwise."""
    r = np.asarray(received, dtype=bool)
    windows = np.lib.stride_tricks.sliding_window_view(r, 4)
    returns = np.any(~windows[:, :-1] & windows[:, 1:], axis=1)
    return np.where(returns, "return", np.where(windows.all(axis=1), "fresh", "gap"))


def jerk_shares(signal: np.ndarray, received: np.ndarray) -> dict[str, float]:
    """The jerk index of a signal (T, M) split by `window_kinds`: each kind's share of the whole (they sum to 1)."""
    d3 = np.abs(np.diff(signal, n=3, axis=0)).mean(axis=1)
    kinds = window_kinds(received)
    total = max(float(d3.sum()), 1e-300)
    return {k: float(d3[kinds == k].sum()) / total for k in KINDS}


def bank_filters() -> tuple[float, tuple[float, ...]]:
    """The gap fill's Kalman filters as the robot has them: (process noise, the measurement noises)."""
    cfg = BrainConfig()
    return cfg.gap_process_noise, cfg.gap_measurement_noise


def kalman_ahead(poses: np.ndarray, h: int, r: float) -> np.ndarray:
    """A bank filter's prediction of each pose (T, F) from the poses up to h ticks before it (rows h...T-1)."""
    k = ConstantVelocityKalman(poses[0], bank_filters()[0], r)
    out = []
    for pose in poses:
        k.tick(pose)
        out.append(k.x[0] + h * k.x[1])
    return np.asarray(out[: len(poses) - h])


def lagged(x: np.ndarray, lags: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Regressors (N * F, lags), the poses h to h + lags - 1 ticks back, newest first, and the targets (N * F,), for
    every frame of one clip (T, F) with that much history."""
    t = np.arange(lags + h - 1, len(x))
    past = np.stack([x[t - h - k] for k in range(lags)], axis=-1)  # (N, F, lags)
    return past.reshape(-1, lags), x[t].reshape(-1)


def _design(clips: list[np.ndarray], std: Any, lags: int, h: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The pooled regressors and targets of the clips long enough, in standardized units, and those clips (raw)."""
    used = [raw for raw in clips if len(raw) >= lags + h + 1]
    pairs = [lagged(std.apply(raw), lags, h) for raw in used]
    return np.concatenate([a for a, _ in pairs]), np.concatenate([y for _, y in pairs]), used


def predictability(clips: list[np.ndarray], std: Any, horizons: tuple[int, ...] = (1, 2, 3), lags: int = 8,
                   fit_clips: list[np.ndarray] | None = None) -> dict[str, dict[str, float]]:
    """Per horizon h, on the clips' raw poses (T, F) scored in standardized units: the error of the best of the gap
    fill's Kalman filters on these clips, and against it the linear predictor fitted on the clips themselves (the
    bound), and the one fitted on `fit_clips` (other clips: what such a predictor carries over), L1 (what the jerk
    index grows with) and squared (the MSE)."""
    out = {}
    for h in horizons:
        a, y, used = _design(clips, std, lags, h)
        best: tuple[float, float, np.ndarray] | None = None
        for r in bank_filters()[1]:
            k = np.concatenate([std.apply(kalman_ahead(raw, h, r))[lags - 1 :].reshape(-1) for raw in used]) - y
            if best is None or np.abs(k).mean() < best[0]:
                best = (float(np.abs(k).mean()), r, k)
        assert best is not None
        l1_k, r_best, e_k = best
        row = {"kalman_measurement_noise": r_best, "kalman_l1": round(l1_k, 6)}
        for name, source in (("oracle", None), ("fitted", fit_clips)):
            if name == "fitted" and not source:
                continue
            fa, fy = (a, y) if source is None else _design(source, std, lags, h)[:2]
            coef, *_ = np.linalg.lstsq(fa, fy, rcond=None)
            e = a @ coef - y
            row |= {f"{name}_over_kalman_l1": round(float(np.abs(e).mean()) / l1_k, 4),
                    f"{name}_over_kalman_mse": round(float(np.mean(e**2) / np.mean(e_k**2)), 4)}
        out[str(h)] = row
    return out


def run_predictability(models: Models, seqs: list[Sequence], p_connect: float = 0.5, replicas: int = 2,
                       seed: int = 0, lags: int = 8, fit: list[Sequence] | None = None,
                       out: Path = Path("runs/predictability")) -> dict[str, Any]:
    """Both figures on the sequences: the jerk's shares for the anchored command and the fill of the bank's filter
    that trusts the sensor most at `p_connect` (the dropout experiment's masks; medians over sequences and masks),
    and `predictability` (with the predictor fitted on `fit` too, when given); written to `out`."""
    std = models.decoder.pose_std
    q, r = bank_filters()[0], min(bank_filters()[1])
    shares: dict[str, list[dict[str, float]]] = {"anchored": [], "kalman": []}
    rows = []
    for seq in seqs:
        for rep in range(replicas):
            mask = reception_mask(p_connect, seed, rep, len(seq.features))
            anchored = run_pipeline(models, seq, mask, ANCHORED, boundary=UNBOUNDED).poses
            kalman = ConstantVelocityKalman(seq.features[0], q, r).run(seq.features, mask)
            for name, signal in (("anchored", anchored), ("kalman", kalman)):
                shares[name].append(jerk_shares(std.apply(signal), mask))
                rows.append({"sequence": seq.name, "replica": rep, "signal": name, **shares[name][-1]})
    result = {"results": {"jerk_share": {name: {k: round(float(np.median([s[k] for s in per])), 4) for k in KINDS}
                                         for name, per in shares.items()},
                          "horizons": predictability([s.features for s in seqs], std, lags=lags,
                                                     fit_clips=None if not fit else [s.features for s in fit])},
              "p_connect": p_connect, "replicas": replicas, "lags": lags, "sequences": [s.name for s in seqs],
              "fit": [s.name for s in fit or []]}
    return write_outputs(out, "predictability", result, rows)
