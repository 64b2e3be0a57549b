"""Pose-based fill-in policies (signal E and the baselines teleoperation stacks use) and the reactive clamp.

Each policy takes the newest received pose or None per tick and returns the pose to command (raw unit limb vectors).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from shared.boundary import Box
from shared.features import DEFAULT_GEOMETRY, NUM_FEATURES, ArmGeometry, arm_points, renormalize


class PosePolicy(ABC):
    """Fills ticks without a fresh pose."""

    def __init__(self, initial: np.ndarray) -> None:
        self.initial = np.asarray(initial, dtype=np.float64).copy()

    @abstractmethod
    def tick(self, pose: np.ndarray | None) -> np.ndarray:
        """One tick: the fresh pose (18,) or None -> the commanded pose (18,)."""

    def run(self, poses: np.ndarray, received: np.ndarray) -> np.ndarray:
        """Offline: a pose stream (T, 18) with a received mask (T,) -> commanded poses (T, 18)."""
        return np.stack([self.tick(p if ok else None) for p, ok in zip(poses, received, strict=True)])


class HoldLastPose(PosePolicy):
    """Signal E: a lost frame repeats the last received pose."""

    def __init__(self, initial: np.ndarray) -> None:
        super().__init__(initial)
        self.last = self.initial.copy()

    def tick(self, pose: np.ndarray | None) -> np.ndarray:
        """Hold."""
        if pose is not None:
            self.last = np.asarray(pose, dtype=np.float64).copy()
        return self.last.copy()


class LinearExtrapolation(PosePolicy):
    """A lost frame continues the last received velocity, for at most `max_ticks`, then holds."""

    def __init__(self, initial: np.ndarray, max_ticks: int = 10) -> None:
        super().__init__(initial)
        self.max_ticks = max_ticks
        self.last = self.initial.copy()
        self.velocity = np.zeros(NUM_FEATURES)  # per tick
        self.since = 0

    def tick(self, pose: np.ndarray | None) -> np.ndarray:
        """Extrapolate."""
        if pose is not None:
            pose = np.asarray(pose, dtype=np.float64)
            self.velocity = (pose - self.last) / (self.since + 1)
            self.last, self.since = pose.copy(), 0
            return pose.copy()
        self.since += 1
        return renormalize(self.last + self.velocity * min(self.since, self.max_ticks))


class KalmanBank:
    """Constant-velocity Kalman filters per feature that differ in the sensor noise they assume, run as one: every
    tick predicts, a received pose corrects. A filter's covariance does not depend on the poses, so it is one 2 x 2
    per filter for all features. State x (K, 2, F): position and velocity per tick."""

    def __init__(self, initial: np.ndarray, process_noise: float, measurement_noise: tuple[float, ...] | list[float]
                 ) -> None:
        k = len(measurement_noise)
        assert k >= 1, "at least one filter"
        self.x = np.zeros((k, 2, NUM_FEATURES))
        self.x[:, 0] = np.asarray(initial, dtype=np.float64)
        self.p = np.tile(np.eye(2), (k, 1, 1))  # (K, 2, 2)
        self.q = process_noise * np.array([[0.25, 0.5], [0.5, 1.0]])  # white-acceleration model, dt = 1 tick
        self.r = np.asarray(measurement_noise, dtype=np.float64)  # (K,)

    def tick(self, pose: np.ndarray | None) -> np.ndarray:
        """Predict, then update with the pose when there is one; every filter's position estimate (K, F), raw."""
        x, p = self.x, self.p
        x[:, 0] += x[:, 1]  # F = [[1, 1], [0, 1]]
        p00, p01, p10, p11 = p[:, 0, 0], p[:, 0, 1], p[:, 1, 0], p[:, 1, 1]
        p = np.stack([np.stack([p00 + p01 + p10 + p11, p01 + p11], -1), np.stack([p10 + p11, p11], -1)], 1) + self.q
        if pose is not None:
            innov = np.asarray(pose, dtype=np.float64) - x[:, 0]  # (K, F)
            gain = p[:, :, 0] / (p[:, 0, 0] + self.r)[:, None]  # (K, 2)
            x += gain[:, :, None] * innov[:, None, :]
            p = p - gain[:, :, None] * p[:, None, 0, :]
        self.p = p
        return x[:, 0].copy()

    def predictions(self) -> np.ndarray:
        """Every filter's pose for the next tick (K, F), renormalized, without taking a tick."""
        return renormalize(self.x[:, 0] + self.x[:, 1])


class ConstantVelocityKalman(PosePolicy):
    """A constant-velocity Kalman filter per feature: predicts every tick, corrects when a pose arrives (a bank of
    one `KalmanBank` filter).

    The noise defaults are placeholders: the experiments tune both on validation clips (experiments/tuning.py).
    """

    def __init__(self, initial: np.ndarray, process_noise: float = 1e-3, measurement_noise: float = 1e-4) -> None:
        super().__init__(initial)
        self.bank = KalmanBank(self.initial, process_noise, [measurement_noise])

    @property
    def x(self) -> np.ndarray:
        """(2, F): position and velocity per tick."""
        return self.bank.x[0]

    def tick(self, pose: np.ndarray | None) -> np.ndarray:
        """Predict, then update with the pose when there is one."""
        return renormalize(self.bank.tick(pose)[0])


class GaussianProcessBank:
    """The next pose as a Gaussian process's mean given the last `lags` received poses at the ticks they came, one
    per length scale: a squared-exponential kernel of length scale `ell` ticks (how long the motion keeps its course)
    around an unknown constant level (ordinary kriging: the weights sum to one, so a pose at rest is predicted as it
    is), each feature alike. A linear predictor of the received poses that needs no two of them on consecutive ticks:
    lost frames are simply not among its samples. The length scale that fits a motion depends on how fast it changes
    at the tick rate, so the gap fill holds a few and weighs them by how well they predict (`GapPredictors`); they
    share their samples. The weights depend only on the sample ticks, so they are kept per pattern."""

    def __init__(self, initial: np.ndarray, ells: tuple[float, ...] | list[float], lags: int = 8,
                 noise: float = 1e-5) -> None:
        assert all(ell > 0 for ell in ells) and lags >= 1, f"bad length scales {ells} or lags {lags}"
        self.ells, self.lags, self.noise = tuple(float(e) for e in ells), lags, noise
        self.t = 0  # this tick
        self.ticks: list[int] = [0]  # the received poses' ticks, oldest first
        self.poses: list[np.ndarray] = [np.asarray(initial, dtype=np.float64)]
        self._weights: dict[tuple[int, ...], np.ndarray] = {}

    def _solve(self, ago: tuple[int, ...]) -> np.ndarray:
        """The kriging weights of the samples `ago` ticks before the predicted one, per length scale (E, n)."""
        x = -np.asarray(ago, dtype=np.float64)
        n = len(x)
        out = np.empty((len(self.ells), n))
        for e, ell in enumerate(self.ells):
            system = np.ones((n + 1, n + 1))
            system[:n, :n] = np.exp(-((x[:, None] - x[None, :]) ** 2) / (2.0 * ell**2)) + self.noise * np.eye(n)
            system[n, n] = 0.0
            out[e] = np.linalg.solve(system, np.r_[np.exp(-(x**2) / (2.0 * ell**2)), 1.0])[:n]
        return out

    def predict(self) -> np.ndarray:
        """The next tick's pose per length scale (E, F), without taking a tick."""
        ago = tuple(self.t + 1 - k for k in self.ticks)  # how many ticks before the predicted one each sample is
        w = self._weights.get(ago)
        if w is None:
            w = self._solve(ago)
            if len(self._weights) < 4096:
                self._weights[ago] = w
        return np.asarray(w @ np.asarray(self.poses))

    def tick(self, pose: np.ndarray | None) -> None:
        """Move to the next tick, taking its pose in when one was received."""
        self.t += 1
        if pose is not None:
            self.ticks.append(self.t)
            self.poses.append(np.asarray(pose, dtype=np.float64))
            del self.ticks[: -self.lags], self.poses[: -self.lags]


class GapPredictors:
    """Fills a gap in the received poses with a blend of predictors, each weighted by how well it predicted the
    received poses: the decoder's continuation (given each tick, offset by its error at the last received pose), a
    bank of constant-velocity Kalman filters that differ in the sensor noise they assume, and the held pose. Weight
    1 / error^power, the errors averaged over the frames received so far, at most the last `error_frames` (an
    exponential mean), one error per gap length up to `horizons` ticks (a received pose scores every predictor at
    the length of the gap before it). Through a gap the weights start from the one-tick ones and move
    `weight_rate` of the way towards those of the gap's length each tick, so the blend does not jump as the
    predictor that fits the gap changes (a filter's extrapolation for a short gap, the hold or the decoder's for a
    long one).
    A clean tracker makes the prediction of the filter that trusts it the best, a noisy one that of a filter that
    smooths it (or the decoder's, or the hold). `received` gives the same blend of what each predictor makes of the
    received pose (the multiple-model filter of tracking): a filter's estimate; for the decoder, which predicts the
    motion, the pose itself; for the hold, the estimate of the filter that smooths most (a sensor whose next pose is
    best guessed by holding the last is a noisy one). With `gp_ells`, Gaussian-process predictors of the received
    poses at those length scales join the bank after the hold (their estimate of a received pose: the pose)."""

    def __init__(self, initial: np.ndarray, process_noise: float, measurement_noise: tuple[float, ...],
                 error_frames: float, power: float = 4.0, horizons: int = 1, weight_rate: float = 1.0,
                 gp_ells: tuple[float, ...] = ()) -> None:
        assert len(measurement_noise) >= 1, "at least one Kalman filter"
        assert horizons >= 1, "at least one horizon"
        self.kalmans = KalmanBank(initial, process_noise, measurement_noise)
        self.gps = GaussianProcessBank(initial, gp_ells) if gp_ells else None
        self.n_gps = len(gp_ells)
        self.smoothest = int(np.argmax(measurement_noise))  # the filter that trusts the sensor least
        # mean squared prediction error of each predictor (as `_predictions`) h ticks after the last received pose,
        # h = 1 ... horizons (the last also for every longer gap), scored on the received poses at that horizon
        self.error = np.full((horizons, len(measurement_noise) + 2 + self.n_gps), 1e-3)
        self.rate = 1.0 - float(np.exp(-1.0 / error_frames))
        self.scored = np.zeros(horizons, dtype=np.int64)  # poses scored per horizon: the mean is over these until
        # there are `error_frames` of them
        self.since = 0  # ticks since the last received pose
        self.power = power
        self.bias = np.zeros(NUM_FEATURES)  # the received pose minus the decoder's, at the last fresh tick
        self.last = np.array(initial, dtype=np.float64)
        self.weight_rate = weight_rate  # how far a gap's weights move each tick towards its horizon's (1: at once)
        self.weights: np.ndarray | None = None  # the gap's weights at its last tick, once it starts

    def _predictions(self, decoded: np.ndarray) -> np.ndarray:
        """Each predictor's pose for this tick (decoder, the filters, hold, the Gaussian processes), without taking a
        tick."""
        rows = [(decoded + self.bias)[None], self.kalmans.predictions(), self.last[None]]
        if self.gps is not None:
            rows.append(renormalize(self.gps.predict()))
        return np.concatenate(rows)

    def _weights(self, h: int = 1) -> np.ndarray:
        """The predictors' weights h ticks after the last received pose: by their errors at that horizon, or at the
        longest shorter one scored so far."""
        b = min(h, len(self.error)) - 1
        while b > 0 and self.scored[b] == 0:
            b -= 1
        inverse = np.maximum(self.error[b], 1e-12) ** -self.power
        return np.asarray(inverse / inverse.sum())

    def received(self, pose: np.ndarray, decoded: np.ndarray) -> np.ndarray:
        """A fresh tick: score each predictor on `pose`, take it in (`decoded`: the decoder's prediction of it), and
        return the blend of the estimates (not renormalized)."""
        b = min(self.since + 1, len(self.error)) - 1
        self.scored[b] += 1
        miss = np.sum((self._predictions(decoded) - pose) ** 2, axis=1)
        self.error[b] += max(self.rate, 1.0 / self.scored[b]) * (miss - self.error[b])
        filtered = renormalize(self.kalmans.tick(pose))
        if self.gps is not None:
            self.gps.tick(pose)
        estimates = np.concatenate([pose[None], filtered, filtered[self.smoothest][None],
                                    np.broadcast_to(pose, (self.n_gps, len(pose)))])
        self.bias, self.last, self.weights, self.since = pose - decoded, np.array(pose, dtype=np.float64), None, 0
        return np.asarray(self._weights() @ estimates)

    def seed(self, poses: np.ndarray) -> None:
        """Take in poses already known (a decoder's context): the filters' states and the held pose."""
        for pose in np.asarray(poses, dtype=np.float64):
            self.kalmans.tick(pose)
            if self.gps is not None:
                self.gps.tick(pose)
        self.last = np.array(poses[-1], dtype=np.float64)

    def lost(self, decoded: np.ndarray) -> np.ndarray:
        """A lost tick: the blend's pose (`decoded`: the decoder's continuation this tick), not renormalized."""
        predicted = self._predictions(decoded)  # a filter's lost tick is its prediction
        self.kalmans.tick(None)
        if self.gps is not None:
            self.gps.tick(None)
        self.since += 1
        self.weights = self._gap_weights(self.since)
        return np.asarray(self.weights @ predicted)

    def predict(self, decoded: np.ndarray) -> np.ndarray:
        """The blend's pose for this tick without taking a tick (the pose a returning frame glides from)."""
        return np.asarray(self._gap_weights(self.since + 1) @ self._predictions(decoded))

    def _gap_weights(self, h: int) -> np.ndarray:
        """The weights h ticks into a gap: from the one-tick weights at its start, `weight_rate` of the way towards
        the horizon's each tick, so the blend changes predictor smoothly as the gap grows."""
        if self.weights is None:
            return self._weights(1)
        return np.asarray(self.weights + self.weight_rate * (self._weights(h) - self.weights))


class OneEuroHold(PosePolicy):
    """Signal E through a One-Euro filter (Casiez et al., CHI 2012), the standard smoother of pose trackers.

    The held stream is filtered every tick: a low-pass whose cut-off rises with the signal's speed, so slow motion is
    smoothed hard and fast motion follows with little lag. `min_cutoff_hz` and `beta` are tuned on validation clips.
    """

    def __init__(self, initial: np.ndarray, min_cutoff_hz: float = 1.0, beta: float = 0.1, d_cutoff_hz: float = 1.0,
                 rate_hz: float = 30.0) -> None:
        super().__init__(initial)
        self.min_cutoff_hz, self.beta, self.d_cutoff_hz, self.rate_hz = min_cutoff_hz, beta, d_cutoff_hz, rate_hz
        self.hold = HoldLastPose(initial)
        self.x = self.initial.copy()
        self.dx = np.zeros(NUM_FEATURES)  # filtered derivative [1/s]

    def _alpha(self, cutoff_hz: np.ndarray | float) -> np.ndarray:
        tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff_hz))
        return 1.0 / (1.0 + tau * self.rate_hz)

    def tick(self, pose: np.ndarray | None) -> np.ndarray:
        """Hold, then filter."""
        raw = self.hold.tick(pose)
        self.dx += self._alpha(self.d_cutoff_hz) * ((raw - self.x) * self.rate_hz - self.dx)
        self.x = self.x + self._alpha(self.min_cutoff_hz + self.beta * np.abs(self.dx)) * (raw - self.x)
        return renormalize(self.x)


class RedundantPlayout(PosePolicy):
    """What a network engineer tries first: each packet carries the last `redundancy` poses, and the robot plays out
    `delay_frames` late, so a pose lost in its own packet usually arrives in the next one; a pose that never arrives
    in time is held. Scored at the wall time it is played, the delay costs it.

    `tick` takes a packet: its poses newest first (K, 18), or one pose (18,), or None.
    """

    def __init__(self, initial: np.ndarray, redundancy: int = 3, delay_frames: int = 1) -> None:
        super().__init__(initial)
        assert redundancy >= 1 and delay_frames >= 0, f"bad redundancy {redundancy} or delay {delay_frames}"
        self.redundancy, self.delay_frames = redundancy, delay_frames
        self.t = -1
        self.buffer: dict[int, np.ndarray] = {}
        self.last = self.initial.copy()

    def tick(self, pose: np.ndarray | None) -> np.ndarray:
        """One tick: store the packet's poses by frame, play out the frame `delay_frames` back."""
        self.t += 1
        if pose is not None:
            for k, p in enumerate(np.atleast_2d(np.asarray(pose, dtype=np.float64))[: self.redundancy]):
                self.buffer.setdefault(self.t - k, p)
        due = self.t - self.delay_frames
        if due in self.buffer:
            self.last = self.buffer[due].copy()
        for k in [k for k in self.buffer if k <= due]:
            del self.buffer[k]
        return self.last.copy()

    def run(self, poses: np.ndarray, received: np.ndarray) -> np.ndarray:
        """Offline: the packet of frame t carries poses t, t-1, ... (newest first)."""
        r = self.redundancy
        packets = [poses[max(0, t - r + 1) : t + 1][::-1] for t in range(len(poses))]
        return np.stack([self.tick(pk if ok else None) for pk, ok in zip(packets, received, strict=True)])


POLICIES: dict[str, type[PosePolicy]] = {
    "hold": HoldLastPose,
    "extrapolate": LinearExtrapolation,
    "kalman": ConstantVelocityKalman,
    "one_euro": OneEuroHold,
    "redundant": RedundantPlayout,
}


class ReactiveClamp:
    """The reactive safety mechanism: an arm whose points leave the boundary keeps its last in-bound pose."""

    def __init__(self, boundary: Box, initial: np.ndarray, geometry: ArmGeometry = DEFAULT_GEOMETRY) -> None:
        self.boundary = boundary
        self.geometry = geometry
        self.last_inside = np.asarray(initial, dtype=np.float64).copy()
        assert self.arm_outside(self.last_inside).sum() == 0, "the initial pose must lie inside the boundary"

    def arm_outside(self, pose: np.ndarray) -> np.ndarray:
        """Per arm (2,), whether any of its elbow, wrist or hand tip is outside."""
        pts = arm_points(pose, self.geometry)[:, 1:]  # (arm, 3, xyz)
        return np.asarray(self.boundary.outside(pts).any(axis=(1, 2)))

    def clamp_start(self, pose: np.ndarray) -> np.ndarray:
        """A starting pose for `last_inside`: the pose where each arm is inside, the current one where not."""
        out = np.asarray(pose, dtype=np.float64).copy()
        for arm in np.nonzero(self.arm_outside(out))[0]:
            out[9 * arm : 9 * arm + 9] = self.last_inside[9 * arm : 9 * arm + 9]
        return out

    def __call__(self, pose: np.ndarray) -> tuple[np.ndarray, bool]:
        """The clamped pose and whether anything was clamped (`crossings` of the pose before it are eq. 32's)."""
        out = np.asarray(pose, dtype=np.float64).copy()
        bad = self.arm_outside(out)
        for arm in np.nonzero(bad)[0]:
            out[9 * arm : 9 * arm + 9] = self.last_inside[9 * arm : 9 * arm + 9]
        self.last_inside = out.copy()
        return out, bool(bad.any())
