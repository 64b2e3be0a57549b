"""The operator's frames' arrivals as the robot's loop reads them: the phase its ticks lock to, and the rate the
frames come at."""

from __future__ import annotations

from typing import Any

import numpy as np


class PhaseLock:
    """Shift a fixed-rate tick's phase so each tick comes just after the operator's frame arrives.

    Without it a frame waits for the next tick a uniform 0 to 1 period (33 ms at 30 Hz), the largest share of capture
    to command. The recent arrivals it is given (the receiver keeps them) are taken as phases of the tick grid; the
    tick goes to their `quantile` (so nearly every frame is in before its tick: one that misses waits a whole period)
    plus `margin_s`.
    Arrivals that do not keep the tick's rate (a 25 fps camera against a 30 Hz tick) spread over every phase; with
    their concentration (the circular mean's length) below `min_concentration` there is nothing to lock to, and the
    phase stays. Once locked, each tick moves at most `max_step_s`, so the tick intervals stay within the period +-
    that while the phase follows the arrivals' slow drift; the tick that finds the lock moves the whole way at once
    (one interval up to half a period longer or shorter), so an operator's first frames do not wait up to a period
    each while the phase walks there.
    """

    def __init__(self, period_s: float, quantile: float = 0.995, margin_s: float = 1e-3,
                 min_concentration: float = 0.35, max_step_s: float = 3e-3, min_frames: int = 6) -> None:
        self.period_s = period_s
        self.quantile = quantile
        self.margin_s = margin_s
        self.min_concentration = min_concentration
        self.max_step_s = max_step_s
        self.min_frames = min_frames  # arrivals needed before the phase moves (0.2 s at 30 Hz)
        self.locked = False
        self.concentration = 0.0

    def _wrap(self, x: np.ndarray | float) -> Any:
        return (x + self.period_s / 2) % self.period_s - self.period_s / 2

    def correction_s(self, arrivals_s: np.ndarray, tick_s: float) -> float:
        """How much later the ticks after `tick_s` (a deadline, same clock as the arrivals) should come [s]."""
        a = np.asarray(arrivals_s, dtype=float)
        if len(a) < self.min_frames:
            self.locked = False
            return 0.0
        phase = (a - tick_s) % self.period_s
        mean = np.exp(2j * np.pi * phase / self.period_s).mean()
        self.concentration = float(abs(mean))
        finding = not self.locked  # not held before this tick: if it holds now, this tick finds it
        self.locked = self.concentration >= self.min_concentration
        if not self.locked:
            return 0.0
        centre = float(np.angle(mean)) / (2 * np.pi) * self.period_s
        spread = self._wrap(phase - centre)
        k = min(len(spread) - 1, int(np.ceil(self.quantile * (len(spread) - 1))))  # the quantile, rounded up: a
        # partition costs a tenth of np.quantile's 50 us a tick
        want = float(self._wrap(centre + np.partition(spread, k)[k] + self.margin_s))
        return want if finding else float(np.clip(want, -self.max_step_s, self.max_step_s))


class FrameRate:
    """The operator's capture rate from its frames' own stamps and sequence numbers (a run's first frame to its
    newest, so lost frames do not bias it), and whether the robot's tick rate can lock onto it.

    The phase lock needs the frames to come every tick or every k-th tick (a 15 fps camera at 30 Hz); a camera a
    little slower than the tick (25 fps at 30 Hz) drifts through every phase, and each frame then waits up to a
    tick for its use. That is worth telling the user once, with the rate that would lock."""

    def __init__(self, tick_hz: float, min_s: float = 3.0, tolerance: float = 0.03) -> None:
        self.tick_hz = tick_hz
        self.min_s = min_s  # of a run's frames before its rate is known
        self.tolerance = tolerance  # relative: a ratio of tick rate to frame rate this near an integer locks
        self._first: tuple[int, int, int] | None = None  # run, seq, t_ns of the run's first frame
        self._last: tuple[int, int] | None = None  # seq, t_ns of its newest
        self._named = False  # this run's rate has been reported as one the tick cannot lock onto

    def add(self, run: int, seq: int, t_ns: int) -> None:
        """One received frame."""
        if self._first is None or self._first[0] != run or self._last is None or seq <= self._last[0]:
            self._first, self._last, self._named = (run, seq, t_ns), (seq, t_ns), False
        else:
            self._last = (seq, t_ns)

    @property
    def hz(self) -> float | None:
        """The current run's frame rate [Hz], once it has lasted `min_s`; None before."""
        if self._first is None or self._last is None:
            return None
        span_s = (self._last[1] - self._first[2]) / 1e9
        return None if span_s < self.min_s else (self._last[0] - self._first[1]) / span_s

    @property
    def run(self) -> int | None:
        """The run the rate is of."""
        return None if self._first is None else self._first[0]

    def hint(self) -> str | None:
        """Once a run, when its rate is `unlockable`: what to tell the user; None otherwise."""
        hz = self.hz
        if self._named or hz is None or not self.unlockable():
            return None
        self._named = True
        return (f"the operator's frames come at {hz:.1f} Hz and the robot ticks at {self.tick_hz:g} Hz: no phase lock "
                f"can hold, so a frame waits up to a tick ({1e3 / self.tick_hz:.0f} ms) for its use; "
                f"plbm-robot --tick-hz {hz:.0f} would use each one as it arrives")

    def unlockable(self) -> bool:
        """The frames come slower than the ticks, and not every k-th tick: no phase lock can hold."""
        hz = self.hz
        if hz is None or hz <= 0 or hz >= self.tick_hz * (1 - self.tolerance):
            return False
        ratio = self.tick_hz / hz
        return abs(ratio - round(ratio)) > self.tolerance * ratio
