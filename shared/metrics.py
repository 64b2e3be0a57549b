"""The metrics every test, experiment and benchmark uses (DESIGN §6)."""

from __future__ import annotations

import numpy as np
from dtaidistance import dtw

from shared.boundary import Boundary
from shared.features import DEFAULT_GEOMETRY, ArmGeometry, arm_points


def jerk_index(y: np.ndarray) -> float:
    """Eq. (31): mean |third finite difference| over frames and features of a signal (T, M), per frame."""
    assert y.ndim == 2, f"expected (T, M), got {y.shape}"
    if len(y) < 4:
        return 0.0
    return float(np.mean(np.abs(np.diff(y, n=3, axis=0))))


def mse(x: np.ndarray, y: np.ndarray) -> float:
    """Eq. (33): mean squared error of two signals (T, M) of the same shape."""
    assert x.shape == y.shape, f"shapes differ: {x.shape} vs {y.shape}"
    return float(np.mean((x - y) ** 2))


def lag_frames(x: np.ndarray, y: np.ndarray, max_lag_frames: int = 25) -> int:
    """The shift s in -max..max with the least MSE of x[t] against y[t - s]: how many frames x runs behind y.

    Positive: x is late (a delayed copy of y has lag +d); negative: x runs ahead. DTW hides this, MSE pays for it.
    """
    assert x.shape == y.shape and x.ndim == 2, f"expected equal (T, M) shapes, got {x.shape} and {y.shape}"
    n = len(x)
    best, best_err = 0, np.inf
    for s in range(-min(max_lag_frames, n - 1), min(max_lag_frames, n - 1) + 1):
        a, b = (x[s:], y[: n - s]) if s >= 0 else (x[: n + s], y[-s:])
        err = float(np.mean((a - b) ** 2))
        if err < best_err - 1e-12 or (abs(err - best_err) <= 1e-12 and abs(s) < abs(best)):
            best, best_err = s, err
    return best


def dtw_align(x: np.ndarray, y: np.ndarray, band_frames: int | None = None) -> np.ndarray:
    """Align x (T1, M) onto y's time axis (T2, M) by DTW with a Sakoe-Chiba band.

    Returns x' (T2, M): for each frame of y, the mean of the frames of x the warping path matches to it.
    """
    assert x.ndim == 2 and y.ndim == 2 and x.shape[1] == y.shape[1], f"bad shapes {x.shape}, {y.shape}"
    window = None if band_frames is None else max(int(band_frames), abs(len(x) - len(y)) + 1)
    a, b = (np.ascontiguousarray(s if s.shape[1] > 1 else s[:, 0], dtype=np.float64) for s in (x, y))
    path = dtw.warping_path(a, b, use_ndim=x.shape[1] > 1, use_c=True, window=window)
    idx = np.asarray(path)  # (L, 2): (index in x, index in y)
    sums = np.zeros_like(y, dtype=np.float64)
    counts = np.zeros(len(y))
    np.add.at(sums, idx[:, 1], x[idx[:, 0]])
    np.add.at(counts, idx[:, 1], 1.0)
    return sums / counts[:, None]


def mse_dtw(x: np.ndarray, y: np.ndarray, band_frames: int | None = 25) -> float:
    """DTW-aligned MSE (eq. 29/33): x aligned onto y, then `mse` against y."""
    return mse(dtw_align(x, y, band_frames), y)


def collision_points(features: np.ndarray, boundary: Boundary, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> int:
    """Eq. (32): (point, axis, frame) values outside the boundary, for elbows, wrists and hand tips.

    features: unit limb vectors (T, 18), not standardized; points are rebuilt with `geometry`, shoulder-anchored.
    """
    pts = arm_points(features, geometry)[..., 1:, :]  # (T, arm, 3 points, xyz) without the shoulders
    return boundary.count(pts.reshape(len(features), 6, 3))


def wrist_speed(features: np.ndarray, fps: float, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """Speed [m/s] of each wrist (T-1, 2) from unit limb vectors (T, 18)."""
    wrists = arm_points(features, geometry)[:, :, 2, :]  # (T, arm, xyz)
    return np.linalg.norm(np.diff(wrists, axis=0), axis=-1) * fps


def ldlj(speed: np.ndarray, fps: float) -> float:
    """Log dimensionless jerk of a speed profile (T,) (Balasubramanian et al., 2015); higher is smoother."""
    dt = 1.0 / fps
    duration = len(speed) * dt
    peak = float(np.max(np.abs(speed)))
    if peak <= 0 or len(speed) < 3:
        return 0.0
    accel_rate = np.gradient(np.gradient(speed, dt), dt)  # d2v/dt2 = jerk magnitude along the path
    integral = float(np.sum(accel_rate**2) * dt)
    return float(-np.log(duration**3 / peak**2 * max(integral, 1e-300)))


def sparc(speed: np.ndarray, fps: float, pad_level: int = 4, cutoff_hz: float = 10.0, amp_threshold: float = 0.05
          ) -> float:
    """Spectral arc length of a speed profile (T,) (Balasubramanian et al., 2015); closer to 0 is smoother.

    The arc length of the normalized magnitude spectrum up to an adaptive cut-off: the highest frequency below
    `cutoff_hz` whose magnitude still reaches `amp_threshold` of the peak.
    """
    n_fft = int(2 ** (np.ceil(np.log2(len(speed))) + pad_level))
    freqs = np.arange(n_fft) * fps / n_fft
    mag = np.abs(np.fft.fft(speed, n_fft))
    if mag.max() <= 0:
        return 0.0
    mag = mag / mag.max()
    sel = freqs <= cutoff_hz
    f, m = freqs[sel], mag[sel]
    above = np.nonzero(m >= amp_threshold)[0]
    f, m = f[above[0] : above[-1] + 1], m[above[0] : above[-1] + 1]
    if len(f) < 2:
        return 0.0
    return float(-np.sum(np.sqrt((np.diff(f) / (f[-1] - f[0])) ** 2 + np.diff(m) ** 2)))


def smoothness(features: np.ndarray, fps: float, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> dict[str, float]:
    """LDLJ and SPARC of the wrist speeds, averaged over both wrists."""
    speed = wrist_speed(features, fps, geometry)
    return {
        "ldlj": float(np.mean([ldlj(speed[:, k], fps) for k in range(2)])),
        "sparc": float(np.mean([sparc(speed[:, k], fps) for k in range(2)])),
    }


class RunningJerk:
    """Eq. (31) over a stream, in constant memory: feed one frame (M,) at a time. With `every` k, only every k-th
    frame counts: a robot ticking at 60 Hz (k 2) reports the jerk of its motion per frame of the paper's 30 Hz, as a
    30 Hz robot would (the third difference of a smooth motion over half the period is an eighth of it)."""

    def __init__(self, every: int = 1) -> None:
        self._last: list[np.ndarray] = []
        self._sum = 0.0
        self._count = 0
        self._every = every
        self._seen = 0

    def add(self, y: np.ndarray) -> None:
        """One more frame."""
        self._seen += 1
        if (self._seen - 1) % self._every:
            return
        self._last.append(np.asarray(y, dtype=np.float64))
        if len(self._last) == 4:
            a, b, c, d = self._last
            self._sum += float(np.abs(d - 3.0 * c + 3.0 * b - a).sum())
            self._count += len(d)
            self._last.pop(0)

    @property
    def value(self) -> float:
        """The jerk index so far (0 before four frames)."""
        return self._sum / self._count if self._count else 0.0


class Window:
    """The last `size` values of a stream, for percentiles over a long-running process in bounded memory."""

    def __init__(self, size: int = 108_000) -> None:
        # written through now (np.zeros would leave its pages to be mapped as the values come): a long-running process
        # holds its whole memory from the start, so a growing resident size is a leak, not a window filling
        self._buf = np.full(size, 0.0)
        self._n = 0

    def add(self, x: float) -> None:
        """One more value."""
        self._buf[self._n % len(self._buf)] = x
        self._n += 1

    def values(self) -> np.ndarray:
        """The kept values (unordered)."""
        return self._buf[: min(self._n, len(self._buf))].copy()

    def __len__(self) -> int:
        return min(self._n, len(self._buf))


def percentiles(x: list[float] | Window) -> dict[str, float]:
    """p50 and p99 (and max) of a list or a window, rounded; zeros when empty."""
    values = x.values() if isinstance(x, Window) else np.asarray(x)
    a = values if len(values) else np.zeros(1)
    return {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "max": round(float(a.max()), 3)}
