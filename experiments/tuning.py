"""Tuning the pose baselines on validation clips (never on test clips): the Kalman filter's noise and the One-Euro
filter's two parameters, by grid search on the same loss masks and scores the experiments use."""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from shared.features import renormalize
from shared.loss import Bernoulli
from shared.metrics import mse
from shared.models.bundle import Models
from shared.policies import ConstantVelocityKalman, OneEuroHold, PosePolicy

ONE_EURO_GRID: dict[str, tuple[float, ...]] = {"min_cutoff_hz": (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0),
                                               "beta": (0.0, 0.1, 0.3, 1.0, 3.0, 10.0)}
KALMAN_GRID: dict[str, tuple[float, ...]] = {"process_noise": (1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1, 3e-1),
                                             "measurement_noise": (1e-5, 1e-4, 1e-3, 3e-3, 1e-2, 3e-2)}
TUNING_P_CONNECT: tuple[float, ...] = (0.3, 0.5, 0.7)
MASK_SEED_OFFSET = 7919  # tuning masks differ from every test mask


@dataclass(frozen=True)
class Tuned:
    """The baselines' parameters, and how they were chosen."""

    kalman: dict[str, float] = field(default_factory=lambda: {"process_noise": 1e-3, "measurement_noise": 1e-4})
    one_euro: dict[str, float] = field(default_factory=lambda: {"min_cutoff_hz": 1.0, "beta": 0.1})
    objective: str = "untuned"
    validation: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {**asdict(self), "validation": list(self.validation)}

    def kalman_policy(self, initial: np.ndarray) -> PosePolicy:
        """The tuned Kalman filter."""
        return ConstantVelocityKalman(initial, **self.kalman)

    def one_euro_policy(self, initial: np.ndarray, **override: float) -> PosePolicy:
        """The tuned One-Euro filter on E (or with some parameters overridden, for the frontier)."""
        return OneEuroHold(initial, **{**self.one_euro, **override})


def tuning_masks(frames: int, seed: int, replicas: int = 2) -> list[np.ndarray]:
    """Bernoulli reception masks for tuning, at `TUNING_P_CONNECT`."""
    out = []
    for p in TUNING_P_CONNECT:
        for r in range(replicas):
            model = Bernoulli(1.0 - p, seed + MASK_SEED_OFFSET)
            m = np.array([not model.dropped(r, k) for k in range(frames)])
            m[0] = True
            out.append(m)
    return out


def _grid_search(make: Any, grid: dict[str, tuple[float, ...]], clips: list[tuple[np.ndarray, np.ndarray]],
                 models: Models, seed: int) -> tuple[dict[str, float], float]:
    """The grid point with the least mean standardized MSE against each clip's target."""
    std = models.decoder.pose_std
    best: tuple[float, dict[str, float]] | None = None
    masks = {len(f): tuning_masks(len(f), seed) for f, _ in clips}
    targets = [std.apply(t) for _, t in clips]
    for values in itertools.product(*grid.values()):
        params = dict(zip(grid, values, strict=True))
        errs = [mse(std.apply(make(f[0], params).run(f, m)), target)
                for (f, _), target in zip(clips, targets, strict=True) for m in masks[len(f)]]
        err = float(np.mean(errs))
        if best is None or err < best[0]:
            best = (err, params)
    assert best is not None
    return best[1], best[0]


REFERENCE_CUTOFF_HZ = 6.0  # human arm motion has little power above this; a tracker's jitter has much


def zero_phase_lowpass(features: np.ndarray, cutoff_hz: float = REFERENCE_CUTOFF_HZ, rate_hz: float = 30.0
                       ) -> np.ndarray:
    """An estimate of the noise-free motion of a recording (T, 18): a non-causal (forward-backward) Butterworth
    low-pass, which no live filter can be, renormalized to unit limb vectors."""
    from scipy.signal import butter, filtfilt

    b, a = butter(2, cutoff_hz / (rate_hz / 2.0))
    if len(features) <= 3 * max(len(a), len(b)):
        return features.copy()
    return renormalize(filtfilt(b, a, features, axis=0))


def tune(models: Models, clips: list[tuple[str, np.ndarray, np.ndarray | None]], seed: int = 0) -> Tuned:
    """Tune on validation clips (name, observed features (T, 18), noise-free truth or None).

    The target is the noise-free motion: where the data knows it (synthetic), that; for a recording, a zero-phase
    low-pass of it. Tuning against the noisy recording itself would always pick "no filter", since a filter cannot
    predict the sensor's noise it is scored against.
    """
    if not clips:
        return Tuned()
    pairs = [(f, zero_phase_lowpass(f) if clean is None else clean) for _, f, clean in clips]
    kalman, _ = _grid_search(lambda x0, p: ConstantVelocityKalman(x0, **p), KALMAN_GRID, pairs, models, seed)
    one_euro, _ = _grid_search(lambda x0, p: OneEuroHold(x0, **p), ONE_EURO_GRID, pairs, models, seed)
    objective = "mse_clean" if all(c is not None for *_, c in clips) else f"mse_lowpass{REFERENCE_CUTOFF_HZ:g}hz"
    return Tuned(kalman, one_euro, objective, tuple(n for n, *_ in clips))
