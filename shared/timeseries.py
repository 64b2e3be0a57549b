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


class StreamResampler:
    """Frames at their own times in, frames on a uniform grid out, as they come (causal): a frame gives the grid
    points since the one before it up to its own time, interpolated linearly between the two. So a source at any
    rate (a webcam that falls to 15 fps in a dim room, a 25 fps camera) reaches a model at the rate it was trained
    at: the encoders' windows span the time they were trained on, not more frames' worth. A grid point within
    `tolerance` of a period of a frame's time is that frame itself (a source at the grid's own rate, with jitter,
    passes through unchanged, one point a frame). After a gap longer than `max_gap_s` (or time going back) the grid
    starts again at the next frame: nothing is made up across it."""

    def __init__(self, fps: float, max_gap_s: float = 0.5, tolerance: float = 0.25) -> None:
        if not fps > 0:
            raise DataError(f"target rate must be positive, got {fps} Hz")
        self.period_s = 1.0 / fps
        self.max_gap_s = max_gap_s
        self.tolerance_s = tolerance * self.period_s
        self._t: float | None = None  # the last frame's time
        self._x: np.ndarray | None = None
        self._next = 0.0  # the next grid point's time

    def push(self, t_s: float, x: np.ndarray) -> np.ndarray:
        """One frame at `t_s` [s] in; the grid points it completes out, (k, ...) with k >= 0, oldest first."""
        x = np.asarray(x, dtype=np.float64)
        if self._t is None or self._x is None or not 0.0 <= t_s - self._t <= self.max_gap_s:
            self._t, self._x, self._next = t_s, x, t_s + self.period_s
            return x[None].copy()
        t0, x0 = self._t, self._x
        out = []
        while self._next <= t_s + self.tolerance_s:
            g = self._next
            if abs(g - t_s) <= self.tolerance_s or t_s <= t0:
                out.append(x)
            else:
                w = (g - t0) / (t_s - t0)
                out.append(x0 + min(max(w, 0.0), 1.0) * (x - x0))
            self._next += self.period_s
        self._t, self._x = t_s, x
        return np.stack(out) if out else np.empty((0, *x.shape))
