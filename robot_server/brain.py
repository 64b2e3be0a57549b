"""The robot's brain: one tick of fill-in, association, decoding, collision search and the safety clamp.

Pure and deterministic: no Zenoh, no wall clock (time is a tick count); the live server and the experiments run the
same code.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from robot_server.anchoring import Anchoring
from robot_server.relaxation import Relaxation
from shared.associator import Associator
from shared.boundary import Box
from shared.data.synth_gestures import GestureSynth, Segment, Subject, rest_pose
from shared.errors import ConfigError, require_positive
from shared.features import DEFAULT_GEOMETRY, ArmGeometry, renormalize, slerp
from shared.models.decoder import Decoder
from shared.models.encoder import FRAME_HZ, Encoder
from shared.policies import ReactiveClamp
from shared.search import CollisionSearch, Constraint, SearchConfig, SearchResult

SOURCES: tuple[str, ...] = ("fresh", "last", "recalled", "rest")


@dataclass(frozen=True)
class BrainConfig:
    """Watchdog times and what the brain may do (the rate and the seed belong to the pipeline's config)."""

    hold_s: float = 1.0  # without frames for this long the last style is no longer trusted: recall
    rest_s: float = 4.0  # without frames for this long the robot moves to its rest pose
    rest_blend_s: float = 1.5  # how long the move to the rest pose takes
    resume_blend_s: float = 0.3  # how long leaving the rest pose takes
    learn: bool = True  # the associator learns online from fresh, coupled frames
    search: bool = True  # run the collision search when the projection leaves the boundary
    commit_frames: int = 4  # a winner (or its correction) is kept this many frame periods before it may be replaced
    # the decoder's frame periods (FRAME_HZ, 30 Hz: a tick each at 30 Hz, two at 60), so it lasts as long at any rate
    follow_correction: bool = True  # keep a winner as a correction on the operator's styles, checked every tick
    # (winner minus the style it replaced, added to each fresh style, so the robot goes on following the operator);
    # False: the winner itself is held for the committed ticks, unchecked (the paper)
    correction_decay_s: float = 0.3  # fade time of a correction no longer needed (follow_correction) [s]; 0: at once
    # A correction is kept past its committed ticks while the operator's own style would still collide
    search_fresh_s: float = 2.0  # anchored: after fresh ticks, check (and search) only this long after a lost one [s]
    # After a tick without a received pose (a lost frame), the projection is checked (and replanned) after fresh
    # ticks too for this long; on a link that has delivered every pose for longer, only after the ticks of a gap,
    # where the decoder's continuation, which the search bends, is in the command (a fresh tick commands the received
    # pose). 0: never after fresh ticks; inf: always. The check
    # and its replans were 42% of a live robot's main thread with every frame arriving (py-spy, demo operator); on a
    # lossy link they keep the continuation bent away from the body before the next gap (Bandai, P 0.3, without
    # them: one self-contact tick in 208 runs, the arm's executed clearance down to 0.2 mm from 12)
    search_after_command: bool = True  # check and replan once the tick's command is out; False: the paper's order
    # (`plan`; a winner drives the ticks after; inside the tick, a replan delays that tick's command 15-25 ms)
    style_smoothing_s: float = 0.1  # time constant of a low-pass on the decoded style [s]; 0 turns it off
    # a held style replaced by a fresh one glides instead of jumping
    recall_smoothing_s: float = 0.4  # the same while recalling, where one node's style may be far from the next
    recall_arms_away: bool = True  # both of the operator's arms out of view: recall their gesture from the faces
    # as for a decoupled operator (the paper's example of decoupling is an operator typing instead of gesturing; a
    # webcam at a desk sees the head and shoulders, the hands on the keyboard below it); the head still follows the
    # operator's. With nothing learned to recall, the frame's own style (its arms at rest). False: the arms rest
    # until the camera sees one again
    recall_sharpness: float | None = 10.0  # the recall blends the nodes, each weighted by its match ** this
    # (its activation over the best node's, `Associator.recall`); None: the best node alone (the paper's eq. 24). On
    # the 15 synthetic validation sequences (`plbm-lab associator`'s protocol, seeds 1100/1200, raw MSE medians,
    # nodes hit 15 times): recalled from another session 0.234 against the best node's 0.284, learned online 0.281
    # against 0.322, with half the jerk; 20 and 30 gave 0.242 and 0.252 (experiments/NOTES.md, 2026-12-24)
    recall_min_hits: int = 2  # nodes seen fewer times than this do not take part in the recall (the paper: tau, 15)
    # A node recalls once it has been hit this often; with the paper's 15 (half a second of frames) a situation
    # learned in this session recalls only after it. On the same validation sequences, blended: learned online 0.179
    # raw MSE (lag 9 frames) against 0.281 (lag 23) at 15, 0.184 at 3, 0.190 at 4, 0.215 at 8; from another
    # session 0.242 at 1-4 against 0.234 at 15. The associator's own `prune_hits` (tau) still counts the nodes that
    # survive pruning, as the paper does
    reanchor_s: float = 0.1  # anchored: after a gap, the command glides onto the received pose over this long [s]
    # when frames return after a gap, the command glides from the gap's fill onto the received pose over this long
    # (or with this time constant, exponential) instead of jumping
    reanchor_profile: Literal["exponential", "min_jerk"] = "min_jerk"  # ... the glide's shape (exponential, ramp)
    # an exponential approach with time constant reanchor_s, or a minimum-jerk ramp (10x^3 - 15x^4 + 6x^5) over
    # reanchor_s
    reanchor_from: Literal["prediction", "command"] = "prediction"  # ... from the gap's fill or the last command
    # prediction: the gap fill's pose for this tick (the motion goes on); command: the last command (the command
    # stands still a tick)
    reanchor_gap_frames: int = 8  # ... after a gap of at least this many frames (a shorter: `reanchor_keep`)
    # a shorter gap's fill is close, and a glide costs accuracy on every frame it lasts
    reanchor_keep: float = 0.27  # ... after a shorter gap, the share of the fill's offset kept a frame period
    # the command on the returning tick keeps this fraction of the fill's offset from the received pose (the fill's
    # pose for the tick minus the received one), and this fraction of what is left each frame period after (each
    # tick at 30 Hz): a geometric glide that starts on the returning tick. 0: the
    # received pose at once (before 2026-12-23). On the 62 Bandai validation takes (two masks, medians): jerk 10-35%
    # lower at P 0.1-0.9 for 0-8% more raw MSE at P <= 0.5 (17-44% at P >= 0.7, where it is small); on the synthetic
    # validation sets (a noisy sensor) jerk 8-30% lower, `mse_clean` up to 3.3% higher (experiments/NOTES.md)
    reanchor_keep_lossy: float = 0.65  # ... the glide's keep where the link delivers few frames (the lossy band)
    # Where the delivered share is at most the first of `reanchor_lossy_band` (the fill's error there dwarfs what
    # the glide adds); `reanchor_keep` at or above the second; in between the two keeps blended linearly. The
    # delivered share is the ticks with a received pose, averaged over `reanchor_loss_window_s`. On the Bandai
    # validation takes (31 of them, two masks) at P 0.1 raw MSE +2.5% for 8.5% less jerk, unchanged at P 0.4 and
    # 0.6; on the synthetic validation sets `mse_clean` +0.7% / +2.1% for 20% / 23% less jerk at P 0.1 / 0.2
    # (experiments/NOTES.md, 2026-12-23). 0.27: off
    reanchor_lossy_band: tuple[float, float] = (0.2, 0.3)  # ... delivered shares: lossy keep below, usual above
    reanchor_loss_window_s: float = 2.0  # ... the delivered share is the ticks with a received pose, over this long [s]
    reanchor_keep_of: Literal["received", "filtered"] = "filtered"  # ... k of the offset from the filtered pose
    # or from the received one: "filtered", k of the fill's offset from the filtered pose, on top of the share of it
    # a noisy sensor's filtered pose already keeps; "received", k of the fill's offset from the received pose in all.
    # The same on a clean tracker; on a noisy one "received" is 0-3% nearer the noise-free motion and 2-16%
    # jerkier (synthetic validation sets), so the smoother one is the default (experiments/NOTES.md, 2026-12-23)
    gap_fill: Literal["predictors", "continuation"] = "predictors"  # anchored: what fills a gap's ticks
    # predictors: the decoder's continuation, a bank of Kalman filters and the held pose, each weighted by how well
    # it predicted the received poses; continuation: the decoder's alone (with --brain.reanchor-s 0.2
    # --brain.reanchor-gap-frames 3, the mode before 2026-12-17)
    gap_error_s: float = 1.5  # ... the predictors' errors averaged over this long
    gap_process_noise: float = 1e-2  # ... the Kalman filters' (the dropout experiment's tuned baseline on Bandai)
    gap_measurement_noise: tuple[float, ...] = (1e-5, 1e-3, 3e-2, 1e-1)  # ... one filter per sensor noise assumed
    gap_horizons: int = 4  # ... the predictors scored at each gap length up to this many steps (1: one score)
    # and weighted by their errors at the gap's length so far (1: one error for every length, the weights fixed for
    # a gap). The predictors take a step a frame period (a tick at 30 Hz, every other at 60), or a tick below 30 Hz
    gap_weight_rate: float = 0.3  # ... how far the weights move each lost step towards the gap length's (1: at once)
    gap_gp_ells: tuple[float, ...] = (3.0, 4.0, 6.0, 8.0)  # ... and Gaussian-process predictors, one a length scale
    # [steps] (`shared.policies.GaussianProcessBank`, of the last received poses; empty: none, the blend before
    # 2026-12-23). On the 62 Bandai validation takes (two masks, medians): raw MSE 2.5-38% lower and jerk 8-21% lower
    # at P 0.3-0.9, 3% more error at P 0.1; on the synthetic validation sets (a noisy sensor) within 3%
    fresh_pose: Literal["filtered", "received"] = "filtered"  # anchored: what a fresh tick's command follows
    # with gap_fill "predictors": the predictors' blend of estimates (a noisy sensor's pose filtered, a clean one's
    # as it is), or the received pose itself
    relax: bool = True  # each tick, move each arm from the search's motion towards the operator's, within bounds
    # each arm of the command moves from the search's motion towards the unconstrained one (the operator's styles
    # decoded without the search), or its nearest safe pose, as far as its points stay in the boundary (the last
    # line keeps it off the body); False: the search's command alone
    relax_return_s: float = 1.0  # the blend returns towards the unconstrained motion at most this fast (0 to 1, s)
    relax_nearest: bool = True  # near the boundary, an arm's target is its nearest safe pose (off: the unconstrained)
    # the nearest pose inside the boundary, in the decoder's standardized units, to the unconstrained pose; off: the
    # unconstrained pose itself, the blend stopping where the arm's points meet the boundary. Anchored decoding's
    # command (the received poses) gets the same
    relax_margin_m: float = 0.03  # how far inside the boundary the relaxed command keeps the arms' points [m]
    # (its nearest pose and its blend): more than the last line's 2 cm (`--safety.guard-box-margin-m`), so the
    # command leaves the last line room (Bandai validation, anchored: the last line acted on 63% of the ticks at
    # 0.01, 14% at 0.03)
    relax_inertia: float = 1.5  # relax_nearest: weight of the last command in the pose solved for (smooths flips)
    # the unconstrained pose is drawn towards the last command by this weight before its nearest safe pose is taken:
    # that pose can flip between two nearly equal ones from tick to tick

    def __post_init__(self) -> None:
        times = ("hold_s", "rest_s", "rest_blend_s", "resume_blend_s", "correction_decay_s", "style_smoothing_s",
                 "recall_smoothing_s", "reanchor_s")
        for name in times:
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"--brain.{name.replace('_', '-')} must be a time of at least 0 s, got {v:g}")
        require_positive("--brain.rest-blend-s", self.rest_blend_s)
        require_positive("--brain.resume-blend-s", self.resume_blend_s)
        require_positive("--brain.relax-return-s", self.relax_return_s)
        require_positive("--brain.recall-sharpness", self.recall_sharpness, none_means="recall the best node alone")
        if self.recall_min_hits < 1:
            raise ConfigError(f"--brain.recall-min-hits must be at least 1, got {self.recall_min_hits}")
        if self.rest_s < self.hold_s:
            raise ConfigError(f"--brain.rest-s ({self.rest_s:g}) must be at least --brain.hold-s ({self.hold_s:g}): "
                              "the robot holds the last style, then recalls, then rests")
        if not (self.relax_margin_m >= 0 and self.relax_inertia >= 0):
            raise ConfigError("--brain.relax-margin-m and --brain.relax-inertia must be at least 0")
        if self.commit_frames < 1 or self.reanchor_gap_frames < 1 or self.gap_horizons < 1:
            raise ConfigError("--brain.commit-frames, --brain.reanchor-gap-frames and --brain.gap-horizons must be at "
                              "least 1")
        require_positive("--brain.gap-error-s", self.gap_error_s)
        if not self.search_fresh_s >= 0:
            raise ConfigError(f"--brain.search-fresh-s must be at least 0 (inf: always), got {self.search_fresh_s}")
        for name in ("reanchor_keep", "reanchor_keep_lossy"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ConfigError(f"--brain.{name.replace('_', '-')} must be in [0, 1), got {getattr(self, name)}")
        lo, hi = self.reanchor_lossy_band
        if not 0.0 <= lo < hi <= 1.0:
            raise ConfigError(f"--brain.reanchor-lossy-band needs 0 <= LOW < HIGH <= 1 (shares), got {lo} {hi}")
        require_positive("--brain.reanchor-loss-window-s", self.reanchor_loss_window_s)
        if not 0.0 < self.gap_weight_rate <= 1.0:
            raise ConfigError(f"--brain.gap-weight-rate must be in (0, 1], got {self.gap_weight_rate}")
        require_positive("--brain.gap-process-noise", self.gap_process_noise)
        if any(not (np.isfinite(ell) and ell > 0) for ell in self.gap_gp_ells):
            raise ConfigError(f"--brain.gap-gp-ells needs positive length scales [steps], got {self.gap_gp_ells}")
        if not self.gap_measurement_noise or min(self.gap_measurement_noise) <= 0:
            raise ConfigError(f"--brain.gap-measurement-noise needs positive values, got {self.gap_measurement_noise}")


@dataclass(frozen=True)
class StyleInput:
    """What the brain takes from a received frame."""

    z_g: np.ndarray | None  # gesture style; None while the operator is decoupled
    z_f: np.ndarray | None  # operator face style
    decoupled: bool = False
    pose: np.ndarray | None = None  # the operator's pose: anchored decoding follows it (and the pose baselines)
    head: tuple[float, float] | None = None  # the operator's head yaw and pitch [rad], when the frame carries them
    lost: int | None = None  # frames of the operator's run that never arrived between the last one taken and this
    # one (None: not known): a frame one tick late is told from a lost one by it (anchored: `search_fresh_s`)
    arms_unseen: bool = False  # the style's window held an arm out of the operator's camera (sent at rest): the
    # robot moves by it, and the associator learns nothing from it (a made-up gesture is no gesture of theirs)
    arms_away: bool = False  # both arms are out of the operator's camera now: recall, as when decoupled
    # (`BrainConfig.recall_arms_away`), while the head follows


@dataclass
class TickOutput:
    """One tick's command and how it came about."""

    pose: np.ndarray  # commanded raw unit limb vectors (18,), inside the boundary
    style: np.ndarray
    source: str
    replanned: bool = False
    search: SearchResult | None = None
    clamped: bool = False
    rest_weight: float = 0.0
    pre_clamp: np.ndarray | None = None  # the command before the reactive clamp (where crossings are counted)


def rest_style(encoder: Encoder, seed: int = 0) -> np.ndarray:
    """The settled style of the rest pose."""
    clip = GestureSynth().clip([Segment("rest", 3.0)], Subject(), np.random.default_rng(seed), noisy=False)
    return encoder.encode_sequence(clip.features())[-1]


class DecoderClock:
    """Steps a decoder at the rate it was trained at (`FRAME_HZ`) whatever the tick's, so its own motion (a gap's
    fill, a recall) keeps its speed at any `--tick-hz`. Each tick moves the decoder's time on by FRAME_HZ / tick_hz
    frames and steps it up to that time (0, 1 or 2 steps a tick), each step with the tick's style, as at 30 Hz. A
    tick that falls between two of its frames carries the last two frames' motion on by the part of a frame it is
    past the last. (Stepping a frame ahead of the tick would feed that frame an earlier tick's style; blending the
    last two frames would lag the pose by a frame.) At 30 Hz: one step a tick, its pose as it is."""

    def __init__(self, tick_hz: float) -> None:
        self.ratio = FRAME_HZ / tick_hz
        self.reset()

    def reset(self) -> None:
        """A new decoder state: the next tick steps it from there."""
        self.ticks = self.steps = 0
        self.prev: np.ndarray | None = None
        self.last: np.ndarray | None = None

    def tick(self, step: Callable[[], np.ndarray]) -> np.ndarray:
        """This tick's raw pose (18,); `step()` advances the decoder a frame and returns its raw pose."""
        self.ticks += 1
        time = self.ticks * self.ratio
        while self.last is None or self.steps <= time - 1.0 + 1e-9:
            self.prev, self.last = self.last, step()
            self.steps += 1
        ahead = time - self.steps  # of a frame, past the last step ([0, 1); 0 at 30 Hz)
        if self.prev is None or ahead <= 1e-9:
            return self.last
        return renormalize(self.last + ahead * (self.last - self.prev))

    def anchor(self, pose: np.ndarray) -> None:
        """The decoder's newest pose was replaced by a received one (anchored decoding): carry on from it."""
        if self.last is not None:
            self.last = np.asarray(pose, dtype=np.float64)


@dataclass
class BrainCounters:
    """Ticks by source, replans, clamps."""

    ticks: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SOURCES, 0))
    replans: int = 0
    clamped: int = 0
    learned: int = 0
    not_learned_arms_unseen: int = 0  # fresh frames the associator did not learn from: an arm was out of view
    not_learned_no_face: int = 0  # ... the frame carried no operator face (none seen lately)
    recalled_arms_away: int = 0  # frames with both of the operator's arms out of view whose gesture was recalled
    poseless: int = 0  # anchored decoding: fresh frames without the operator's pose, decoded from their style
    between_frames: int = 0  # "last" ticks without a frame that lost none: at a tick rate above the frames' (60 Hz
    # and frames at 30: every other tick), the ticks between two frames, counted as "last" in `ticks` too


class Brain:
    """Holds the decoder state, the last style, the associator and the watchdog.

    `tick_hz` turns the watchdog's and the smoothing's seconds into ticks; `seed` seeds the collision search.
    """

    def __init__(self, decoder: Decoder, associator: Associator, boundary: Box, rest_z: np.ndarray,
                 rest: np.ndarray | None = None, cfg: BrainConfig = BrainConfig(),
                 search_cfg: SearchConfig | None = None, geometry: ArmGeometry = DEFAULT_GEOMETRY,
                 clock: Callable[[], float] | None = None, tick_hz: float = 30.0, seed: int = 0,
                 anchored: bool = False, constraint: Constraint | None = None) -> None:
        self.cfg = cfg
        self.tick_hz = tick_hz
        self.anchored = anchored  # re-anchor the decoder on every received pose (its decoder was trained for it)
        self.anchoring = Anchoring(cfg, tick_hz)  # anchored: the command follows the received poses
        self.dec = decoder
        self.associator = associator
        self.boundary = boundary
        self.geometry = geometry
        self.rest = rest_pose() if rest is None else np.asarray(rest, dtype=np.float64)
        self.rest_z = np.asarray(rest_z, dtype=np.float64)
        self.state = decoder.init_state(decoder.pose_std.apply(self.rest))
        kwargs = {} if clock is None else {"clock": clock}
        self.searcher = CollisionSearch(decoder, boundary, geometry, search_cfg or SearchConfig(),
                                        constraint=constraint, **kwargs)
        self.clamp = ReactiveClamp(boundary, self.rest, geometry)
        self.rng = np.random.default_rng(seed)
        self.counters = BrainCounters()
        self.last_style: np.ndarray | None = None
        self.last_face: np.ndarray | None = None
        self.ticks_since_frame: int | None = None  # None: nothing received yet
        self._recalling = False  # the last frame's gesture was recalled (decoupled, arms away): a tick without a
        # frame goes on recalling, instead of going back to the last fresh style for a tick (or to rest, if none came)
        self._posed_ticks = 0  # ticks in a row with a fresh frame and its pose (anchored: `search_fresh_s`)
        self._held_posed: int | None = None  # _posed_ticks before one tick without a frame that followed a posed one
        self.rest_weight = 1.0  # start at rest
        self.winners: list[np.ndarray] = []  # the last winners (follow_correction: their corrections)
        self._committed: tuple[np.ndarray, int] | None = None  # the held winner and its ticks left
        self._pending: tuple[np.ndarray, float] | None = None  # a check for `plan`: (style, its low-pass time)
        self._correction = np.zeros_like(self.rest_z)  # follow_correction: added to the style, fading
        self._commit_left = 0  # follow_correction: ticks the correction is kept whole before it may fade
        self._commit_ticks = max(1, round(cfg.commit_frames * tick_hz / FRAME_HZ))  # commit_frames in ticks
        self.search_ms: deque[float] = deque(maxlen=100_000)  # wall time of the recent replans
        self._smoothed: np.ndarray | None = None
        self._clock = DecoderClock(tick_hz)  # the decoder at its own rate
        self.relaxation = Relaxation(decoder, boundary, geometry, cfg, tick_hz, self.state, DecoderClock(tick_hz))

    def start(self, context_raw: np.ndarray, style: np.ndarray | None = None) -> None:
        """Begin mid-motion (offline experiments): p raw poses as the boundary condition, no rest blend."""
        self.state = self.dec.init_state(self.dec.pose_std.apply(np.asarray(context_raw)))
        self.clamp.last_inside = self.clamp.clamp_start(np.asarray(context_raw)[-1])
        self.rest_weight = 0.0
        self._clock.reset()
        if style is not None:
            self.last_style = self._smoothed = np.asarray(style, dtype=np.float64)
            self.ticks_since_frame = 0
        self.relaxation.restart(self.state, self.last_style if style is not None else None)
        self.anchoring.restart(context_raw if self.anchored else None)  # its fill starts from the context, not rest

    # ------------------------------------------------------------------------------------------------------------
    def _recall(self, audience_z: np.ndarray | None) -> np.ndarray | None:
        observed = {}
        if self.last_face is not None:
            observed["face_operator"] = self.last_face
        if audience_z is not None:
            observed["face_audience"] = audience_z
        if not observed:
            return None
        r = self.associator.recall(observed, "gesture", sharpness=self.cfg.recall_sharpness,
                                   min_hits=self.cfg.recall_min_hits)
        return None if r is None else r.vector

    def choose(self, frame: StyleInput | None, audience_z: np.ndarray | None) -> tuple[np.ndarray, str]:
        """The style to decode this tick and its source, per the watchdog rules (DESIGN §1, §7)."""
        cfg = self.cfg
        if frame is not None:
            self.ticks_since_frame = 0
            # a frame without a face says the operator's face is not seen now: recall goes by the audience alone
            self.last_face = None if frame.z_f is None else np.asarray(frame.z_f, dtype=np.float64)
            self._recalling = False
            if frame.arms_away and cfg.recall_arms_away and not frame.decoupled:
                recalled = self._recall(audience_z)
                if recalled is not None:
                    self.counters.recalled_arms_away += 1
                    self._recalling = True
                    return recalled, "recalled"
            if not frame.decoupled and frame.z_g is not None:
                z = np.asarray(frame.z_g, dtype=np.float64)
                self.last_style = z
                if cfg.learn and audience_z is not None:
                    if self.last_face is None:  # the face it was made with is not known: no pair to learn
                        self.counters.not_learned_no_face += 1
                    elif frame.arms_unseen:
                        self.counters.not_learned_arms_unseen += 1
                    else:
                        self.associator.learn([self.last_face, audience_z, z])
                        self.counters.learned += 1
                return z, "fresh"
            recalled = self._recall(audience_z)
            if recalled is not None:
                self._recalling = True
                return recalled, "recalled"
            return (self.last_style, "last") if self.last_style is not None else (self.rest_z, "rest")
        if self.ticks_since_frame is None:
            return self.rest_z, "rest"
        self.ticks_since_frame += 1
        age_s = self.frame_age_s()
        if age_s <= cfg.rest_s and (self._recalling or age_s > cfg.hold_s):
            recalled = self._recall(audience_z)
            if recalled is not None:
                return recalled, "recalled"
        if self.last_style is None or age_s > cfg.rest_s:
            return self.rest_z, "rest"
        return self.last_style, "last"

    def frame_age_s(self) -> float:
        """Seconds since the last frame (infinite before the first)."""
        return np.inf if self.ticks_since_frame is None else self.ticks_since_frame / self.tick_hz

    def step(self, frame: StyleInput | None, audience_z: np.ndarray | None = None) -> TickOutput:
        """`tick`, then `plan`: one whole tick, for callers with no command to send in between."""
        out = self.tick(frame, audience_z)
        searched = self.plan()
        if searched is not None:
            out.search, out.replanned = searched, True
        return out

    def tick(self, frame: StyleInput | None, audience_z: np.ndarray | None = None) -> TickOutput:
        """The newest fresh frame (or None) and the audience's face style -> this tick's command.

        The projection's check (2-3 ms) and, when the projection leaves the boundary, the search wait for `plan`,
        which the live loop calls once the command is out: the command never waits for either (a replan takes
        15-25 ms), and a winner drives the ticks after this one (the projection looks 20 frames ahead)."""
        style, source = self.choose(frame, audience_z)
        posed = source == "fresh" and frame is not None and frame.pose is not None  # it carries the operator's pose
        out = TickOutput(pose=self.rest, style=style, source=source)
        # the style fed to the decoder glides towards the chosen one: a fresh style after a hold, a recalled node
        # after another, a search winner after the original would otherwise jump
        tau = self.cfg.recall_smoothing_s if source == "recalled" else self.cfg.style_smoothing_s
        free = self.relaxation.free_smoothed
        free_style = free if source == "rest" and free is not None else style
        if source == "rest" and self._smoothed is not None:
            style = self._smoothed  # the decoder keeps its last style; the output blends into the rest pose
        elif self.cfg.search:
            self._posed_ticks = self._count_posed(frame, posed)
            check = not (self.anchored and posed and self._posed_ticks > self.cfg.search_fresh_s * self.tick_hz)
            style = self._avoid(style, tau, out, check)
        style = self._smoothed = self._low_pass(self._smoothed, style, tau)
        pose = self._clock.tick(lambda: self.dec.pose_std.invert(self.dec.step(self.state, style)))
        if self.cfg.relax and self.cfg.search and not self.anchored:
            pose = self.relaxation(pose, free_style, tau, self._low_pass)
        if self.anchored:
            # the fill carries a loss only while the watchdog still holds the last style; a fresh frame without
            # the operator's pose (an operator run with --no-publish-pose) is decoded from its style, as in `style`
            self.counters.poseless += int(source == "fresh" and not posed)
            trusted = posed or (source == "last" and frame is None and self.frame_age_s() <= self.cfg.hold_s)
            received = frame.pose if source == "fresh" and frame is not None else None
            pose = self.anchoring.command(pose, received, trusted, self._anchor)
            if self.cfg.relax and self.cfg.search and self.cfg.relax_nearest:
                # the command follows the received poses, which the search cannot bend: near the boundary it is
                # their nearest safe pose instead
                pose = self.relaxation.last = self.relaxation.nearest(pose)
        # the watchdog's rest: a smooth blend towards the rest pose, and back out when frames return
        step = 1.0 / (self.tick_hz * (self.cfg.rest_blend_s if source == "rest" else self.cfg.resume_blend_s))
        self.rest_weight = float(np.clip(self.rest_weight + (step if source == "rest" else -step), 0.0, 1.0))
        w = self.rest_weight * self.rest_weight * (3 - 2 * self.rest_weight)
        if w > 0:
            pose = slerp(pose, self.rest, w)
        out.pre_clamp = pose
        out.pose, out.clamped = self.clamp(pose)
        out.style, out.rest_weight = style, self.rest_weight
        self.counters.ticks[source] += 1
        n = self.ticks_since_frame
        self.counters.between_frames += int(source == "last" and frame is None and n is not None and n > 0
                                            and self.anchoring.between_frames(n))
        self.counters.clamped += int(out.clamped)
        return out

    def _count_posed(self, frame: StyleInput | None, posed: bool) -> int:
        """The ticks in a row with a received pose, for `search_fresh_s`. A frame that arrives one tick late (after
        one tick without a frame, with no frame of the run lost: jitter, or a machine too busy to deliver it in time)
        is no loss: the count goes on from before that tick, which itself was filled and checked. A longer gap, a
        lost frame, a frame without a pose or one whose losses are not known starts it again."""
        if not posed:  # a count above 0: the tick before was posed
            self._held_posed = self._posed_ticks if frame is None and self._posed_ticks > 0 else None
            return 0
        assert frame is not None
        held, self._held_posed = self._held_posed, None
        return (held if held is not None and frame.lost == 0 else self._posed_ticks) + 1

    def _anchor(self, received: np.ndarray) -> None:
        """Anchored decoding: a received raw pose (18,) replaces the decoder's newest in its context."""
        self.dec.anchor(self.state, self.dec.pose_std.apply(received))
        self._clock.anchor(received)

    def _gain(self, tau_s: float) -> float:
        """The style low-pass's step a tick for time constant `tau_s` > 0."""
        return 1.0 - float(np.exp(-1.0 / (self.tick_hz * tau_s)))

    def _low_pass(self, smoothed: np.ndarray | None, style: np.ndarray, tau_s: float) -> np.ndarray:
        """One tick of the style low-pass from `smoothed` towards `style` (`style` itself when off or first)."""
        return style if tau_s <= 0 or smoothed is None else smoothed + self._gain(tau_s) * (style - smoothed)

    def _glide(self, tau_s: float) -> tuple[np.ndarray, float] | None:
        """The low-pass the decoder's style goes through, for projecting it as the decoder will receive it (a step
        a decoder frame: the projection's frames are the decoder's, `DecoderClock`)."""
        if tau_s > 0 and self._smoothed is not None:
            return self._smoothed, 1.0 - float(np.exp(-1.0 / (FRAME_HZ * tau_s)))
        return None

    def _avoid(self, style: np.ndarray, tau_s: float, out: TickOutput, check: bool = True) -> np.ndarray:
        """Keep a committed winner for a few ticks; otherwise the projection is checked and, when it collides,
        searched: both in `plan`, once the command is out (or now, `search_after_command` off). Without `check` the
        winner or correction so far applies and nothing is checked (`search_fresh_s`)."""
        self._pending = None
        if self.cfg.follow_correction:
            return self._follow(style, tau_s, out, check)
        if self._committed is not None:
            z, left = self._committed
            self._committed = (z, left - 1) if left > 1 else None
            if left == 1 and check and self.cfg.search_after_command:
                # the winner's last tick: it drives this one and the next is decided now, so a new winner follows
                # the old one directly (a tick of the original style between the two would be a jolt)
                self._pending = (style, tau_s)
            return z
        if not check:
            return style
        if self.cfg.search_after_command:
            self._pending = (style, tau_s)
            return style
        if self._collides(style, tau_s):
            result = self._search(style, tau_s, self._commit_ticks)  # this tick takes the winner at once
            out.replanned, out.search = True, result
            return result.style
        return style

    def _fade(self) -> float:
        d = self.cfg.correction_decay_s
        return float(np.exp(-1.0 / (self.tick_hz * d))) if d > 0 else 0.0

    def _follow(self, style: np.ndarray, tau_s: float, out: TickOutput, check: bool = True) -> np.ndarray:
        """`_avoid` with the winner kept as a correction on each tick's style: the corrected style is checked every
        tick (the operator's motion goes on under it), and searched again only when it collides."""
        if self._commit_left > 0:
            self._commit_left -= 1
        else:
            self._correction = self._correction * self._fade()
        if check and self.cfg.search_after_command:
            self._pending = (style, tau_s)
        elif check:
            result = self._follow_check(style, tau_s, ahead=0)
            if result is not None:
                out.replanned, out.search = True, result
                return result.style
        return style + self._correction

    def _follow_check(self, style: np.ndarray, tau_s: float, ahead: int) -> SearchResult | None:
        """The check of the style the next tick (`ahead` 1) or this one (0) decodes, and a search when it collides.
        A correction whose committed ticks are over is kept for another round when the operator's style alone would
        collide and the corrected one would not."""
        kept = self._correction if self._commit_left > 0 or not ahead else self._fade() * self._correction
        if not self._collides(style + kept, tau_s):
            return None
        if ahead and self._commit_left == 0 and np.any(self._correction) and not self._collides(
                style + self._correction, tau_s):
            self._commit_left = self._commit_ticks + ahead
            return None
        return self._search(style, tau_s, self._commit_ticks + ahead)

    def _collides(self, style: np.ndarray, tau_s: float) -> bool:
        """Whether the style's projection from the decoder's state now collides."""
        return self.searcher.collisions(self.state, style, self._glide(tau_s)) > 0

    def plan(self) -> SearchResult | None:
        """The check `tick` left, from the decoder's state after the tick: when the style's projection collides, a
        search for the ticks that follow (None when none ran); its winner drives the next `commit_frames` frame periods
        (held, or as a correction on their styles, which is checked every tick: `follow_correction`)."""
        if self._pending is None:
            return None
        style, tau_s = self._pending
        self._pending = None
        if self.cfg.follow_correction:
            return self._follow_check(style, tau_s, ahead=1)
        if not self._collides(style, tau_s):
            return None
        return self._search(style, tau_s, self._commit_ticks + 1)  # checked again on its last tick

    def _search(self, style: np.ndarray, tau_s: float, commit: int) -> SearchResult:
        """One replan from the decoder's state now; its winner is kept for the next `commit` ticks."""
        follow = self.cfg.follow_correction
        seeds = [style + d for d in self.winners] if follow else self.winners  # a correction follows the operator
        result = self.searcher.search(self.state, style, seeds, self.rng, self._glide(tau_s))
        self.search_ms.append(result.elapsed_ms)
        kept = result.style - style if follow else result.style
        self.winners = [*self.winners[-(self.searcher.cfg.previous_winners - 1) :], kept]
        if follow:
            self._correction, self._commit_left = kept, commit
        else:
            self._committed = (kept, commit)
        self.counters.replans += 1
        return result
