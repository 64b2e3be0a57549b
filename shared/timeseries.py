"""Time-series helpers: gap filling and resampling by timestamps."""

from __future__ import annotations

import numpy as np

from shared.errors import DataError


def fill_gaps(x: np.ndarray) -> np.ndarray:
    """Linearly interpolate NaN runs along axis 0 (edges hold the nearest value); (T, ...) -> (T, ...).

    A column that is NaN in every frame stays NaN.
    """
    flat = x.reshape(len(x), -1).astype(np.float64, copy=True)
    t = np.arange(len(x))
    for col in range(flat.shape[1]):
        ok = np.isfinite(flat[:, col])
        if ok.all() or not ok.any():
            continue
        flat[~ok, col] = np.interp(t[~ok], t[ok], flat[ok, col])
    return flat.reshape(x.shape)


def resample(t_s: np.ndarray, x: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample irregularly timed frames onto a uniform grid by linear interpolation.

    Args:
        t_s: frame times [s] (T,), non-decreasing.
        x: values (T, ...).
        fps: target rate [Hz].

    Returns:
        the uniform times (N,) starting at t_s[0], and the values (N, ...).
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    if fps <= 0:
        raise DataError(f"target rate must be positive, got {fps} Hz")
    if len(t_s) != len(x):
        raise DataError(f"{len(t_s)} timestamps for {len(x)} frames")
    if len(t_s) == 0:
        raise DataError("no frames to resample")
    if np.any(np.diff(t_s) < 0):
        raise DataError("timestamps go backwards")
    # Repeated timestamps: keep the last frame of each.
    keep = np.append(np.diff(t_s) > 0, True)
    t_s, x = t_s[keep], x[keep]
    n = int(np.floor((t_s[-1] - t_s[0]) * fps + 1e-9)) + 1
    grid = t_s[0] + np.arange(n) / fps
    flat = x.reshape(len(x), -1)
    out = np.empty((n, flat.shape[1]), dtype=np.float64)
    for col in range(flat.shape[1]):
        out[:, col] = np.interp(grid, t_s, flat[:, col])
    return grid, out.reshape(n, *x.shape[1:])
