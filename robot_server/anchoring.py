"""Anchored decoding's command: it follows the received poses, a gap's ticks are filled, and the command glides back
onto the received pose when frames return.

Pure: the brain (`robot_server/brain.py`) owns the decoder and hands each tick's prediction in; time is a tick count.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from shared.features import renormalize
from shared.models.encoder import FRAME_HZ
from shared.policies import GapPredictors

if TYPE_CHECKING:
    from robot_server.brain import BrainConfig


def min_jerk_rest(k: int, ticks: float) -> float:
    """What is left of an offset k ticks into a minimum-jerk glide that lasts `ticks` (1 - 10x^3 + 15x^4 - 6x^5,
    x = k / (ticks + 1)); 0 from the end on."""
    x = min(k / (max(ticks, 0.0) + 1.0), 1.0)
    return 1.0 - x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def keep_of_received(keep: float, start: np.ndarray, estimate: np.ndarray, received: np.ndarray) -> float:
    """The share of the offset `start - estimate` a glide keeps so that the command keeps `keep` of `start -
    received` in all: the estimate (a filtered pose) already leans a share a of the way from the received pose
    towards `start` (its offset projected on start's, 0 to 1), so the share is max(keep - a, 0) / (1 - a)."""
    span = start - received
    lean = float(np.clip(np.dot(estimate - received, span) / max(float(np.dot(span, span)), 1e-12), 0.0, 0.999))
    return max(keep - lean, 0.0) / (1.0 - lean)


class Anchoring:
    """The command of anchored decoding, one tick at a time: a received pose is the command (filtered as
    `GapPredictors` has it, with `fresh_pose` "filtered"); through a gap, the blend of `GapPredictors` (`gap_fill`
    "predictors") or the decoder's continuation alone; after a gap, a glide from the fill onto the received pose
    (`reanchor_*`). Past hold_s, decoupled, recalling or resting, the decoder's own motion takes the command over
    from the fill ("handed over"), gliding like a recalled style."""

    def __init__(self, cfg: BrainConfig, tick_hz: float) -> None:
        self.cfg, self.tick_hz = cfg, tick_hz
        self.steps_hz = min(tick_hz, FRAME_HZ)  # the gap fill's steps a second: a tick each, a frame period at most
        self.offset = np.zeros(18)  # command minus received pose, decaying after a re-anchor
        self.offset_tau_s = 0.0  # ... its decay's time constant (reanchor_s; recall_smoothing_s after a hand-over)
        self.ramp: tuple[np.ndarray, int] | None = None  # ... or the offset a min-jerk glide started from, and the
        # ticks since
        self.handed_over = False  # past hold_s or decoupled, the decoder's own motion has the command
        self.gap_frames = 0  # ticks since the last received pose (its frame periods, once it is received)
        self.delivered = 1.0  # the share of recent ticks with a received pose (`reanchor_keep_lossy`)
        self.delivered_n = 0  # ... ticks averaged so far
        self.gap_fill: GapPredictors | None = None  # gap_fill "predictors": what fills a gap
        self.last_command: np.ndarray | None = None

    def restart(self, context: np.ndarray | None = None) -> None:
        """Begin again (offline experiments start mid-motion); with `context` (p, 18), raw unit limb vectors, the
        gap fill starts from it rather than from the first prediction."""
        self.gap_fill, self.last_command, self.handed_over = None, None, False
        if context is not None and self.cfg.gap_fill == "predictors":
            context = renormalize(np.asarray(context, dtype=np.float64))
            self.gap_fill = self.new_gap_fill(context[0])
            self.gap_fill.seed(context)

    def new_gap_fill(self, initial: np.ndarray) -> GapPredictors:
        """A gap fill starting at pose `initial` (18,)."""
        cfg = self.cfg
        return GapPredictors(initial, cfg.gap_process_noise, cfg.gap_measurement_noise,
                             cfg.gap_error_s * self.steps_hz,
                             horizons=cfg.gap_horizons, weight_rate=cfg.gap_weight_rate,
                             gp_ells=cfg.gap_gp_ells)

    def keep(self) -> float:
        """A short gap's glide keep: `reanchor_keep_lossy` on a link that delivers few frames, `reanchor_keep` on
        one that delivers more, blended across `reanchor_lossy_band` (the share of recent ticks with a pose)."""
        cfg = self.cfg
        lo, hi = cfg.reanchor_lossy_band
        w = min(max((self.delivered - lo) / (hi - lo), 0.0), 1.0)  # 0: lossy, 1: not
        return cfg.reanchor_keep_lossy + w * (cfg.reanchor_keep - cfg.reanchor_keep_lossy)

    def between_frames(self, ticks: int) -> bool:
        """Whether the `ticks`-th tick since the last frame opens no new frame period (above 30 Hz: the tick between
        two frames, no frame lost)."""
        return self.gap_periods(ticks) == self.gap_periods(ticks - 1)

    def gap_periods(self, ticks: int) -> int:
        """How many of the decoder's frame periods `ticks` ticks of a gap span: the ticks themselves at 30 Hz, one
        for two ticks at 60 Hz (the tick between two frames is no lost frame)."""
        return ticks if self.tick_hz <= FRAME_HZ else int(ticks * FRAME_HZ / self.tick_hz + 1e-9)

    def command(self, predicted: np.ndarray, pose: np.ndarray | None, fill: bool,
                anchor: Callable[[np.ndarray], None]) -> np.ndarray:
        """This tick's command (18,) from the decoder's raw `predicted` pose and the received `pose` (None: none this
        tick). `fill`: a gap may be filled (False past hold_s, decoupled, recalling or resting: the decoder's own
        motion takes the command over). `anchor(received)` puts a received raw pose into the decoder's context."""
        cfg = self.cfg
        blend = cfg.gap_fill == "predictors"
        posed = pose is not None
        # a tick between two of the frames' periods, at a tick rate above theirs (60 Hz: every other tick without a
        # frame): it holds the last command, and is neither a frame delivered nor one lost
        hold = (self.last_command if not posed and self.gap_fill is not None and fill and not self.handed_over
                and self.between_frames(self.gap_frames + 1) else None)
        if hold is None:
            window = self.steps_hz * cfg.reanchor_loss_window_s  # frame periods
            self.delivered_n += 1  # a link is trusted until it drops frames: the share starts at 1 with the weight
            # of a sixth of the window, then is the mean of the periods since, then of the window's
            rate = max(1.0 / (self.delivered_n + window / 6.0), 1.0 / window)
            self.delivered += rate * (float(posed) - self.delivered)
        if blend and self.gap_fill is None:
            self.gap_fill = self.new_gap_fill(predicted)
        if pose is None:
            self.gap_frames += 1
            if self.gap_fill is None:
                return predicted
            if hold is not None:
                base = hold - self.offset  # the predictors take a tick a frame period
            elif fill and not self.handed_over:
                base = self.gap_fill.lost(predicted)
            else:  # a fill is a guess for a short loss: a long one, or a decoupled operator, is the decoder's
                if not self.handed_over and self.last_command is not None:
                    self.offset, self.offset_tau_s = self.last_command - predicted, cfg.recall_smoothing_s
                    self.ramp = None
                self.handed_over, base = True, predicted
        else:
            received = renormalize(np.asarray(pose, dtype=np.float64))
            self.gap_frames = self.gap_periods(self.gap_frames)  # ticks faster than the frames: the frames'
            # periods the gap spanned (the ticks between two frames are no gap to glide out of)
            anchor(received)
            start: np.ndarray | None = None  # where the command glides from after a gap
            tau_s, ramp = cfg.reanchor_s, cfg.reanchor_profile == "min_jerk"
            keep: float | None = None  # a short gap's geometric glide
            if self.handed_over:  # the fill stood still meanwhile: it starts again from this pose; the command
                # may be far from it, so it glides back as slowly as it left
                start, tau_s = self.last_command, cfg.recall_smoothing_s
                ramp = False
                self.gap_fill = self.new_gap_fill(received) if blend else None
                self.handed_over = False
            elif self.gap_frames >= cfg.reanchor_gap_frames or (self.gap_frames > 0 and self.keep() > 0):
                long_gap = self.gap_frames >= cfg.reanchor_gap_frames
                if long_gap and cfg.reanchor_from == "command" and self.last_command is not None:
                    start = self.last_command
                else:
                    start = renormalize(self.gap_fill.predict(predicted)) if self.gap_fill is not None else predicted
                if not long_gap:  # a short gap's geometric glide: k of the offset left each tick
                    ramp, keep = False, self.keep()
                    tau_s = -1.0 / (FRAME_HZ * np.log(keep))  # k kept a frame period, at any tick rate
            base = received
            if self.gap_fill is not None:
                estimate = self.gap_fill.received(received, predicted)
                if cfg.fresh_pose == "filtered":
                    base = renormalize(estimate)
            if start is not None:
                self.offset, self.offset_tau_s = start - base, tau_s
                self.ramp = (self.offset, 0) if ramp else None
                if ramp:
                    self.offset = self.offset * min_jerk_rest(1, self.tick_hz * tau_s)
                elif keep is not None:
                    if cfg.reanchor_keep_of == "received":
                        keep = keep_of_received(keep, start, base, received)
                    self.offset = self.offset * keep
            self.gap_frames = 0
        command = renormalize(base + self.offset)
        if self.ramp is not None:
            o0, k = self.ramp
            self.ramp = (o0, k + 1)
            self.offset = o0 * min_jerk_rest(k + 2, self.tick_hz * self.offset_tau_s)
        else:
            self.offset *= np.exp(-1.0 / (self.tick_hz * max(self.offset_tau_s, 1e-9)))
        if hold is not None:
            return hold
        self.last_command = command
        return command
