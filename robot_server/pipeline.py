"""The robot's pipeline, one tick at a time: brain (fill-in, association, decoding, search, clamp) -> retargeting ->
joint limits, the velocity limit and the body-aware last line. The live loop and every experiment run this one object,
built from one config that owns the rate and the seed. Pure: arrays and dataclasses in and out; no Zenoh, clock, files
or rerun (the robot's geometry is read once from its MuJoCo model)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from robot_server.body import BodyModel
from robot_server.brain import Brain, BrainConfig, StyleInput, TickOutput, rest_style
from robot_server.retarget import JointLimits, Retargeter
from robot_server.safety import (
    BodyConstraint,
    JointGuard,
    JointSafety,
    JointSafetyConfig,
    SafetyConfig,
    compile_kernels,
)
from shared.associator import Associator
from shared.boundary import DEFAULT_BOUNDARY, Box
from shared.errors import ConfigError, require_positive
from shared.models.bundle import Models
from shared.models.encoder import FRAME_HZ
from shared.search import SearchConfig, SearchResult

FOREVER_S = 1e9  # a watchdog time that never fires (offline experiments decide every frame's fate themselves)


@dataclass(frozen=True)
class DecodingConfig:
    """How the decoder turns styles into motion."""

    mode: Literal["style", "anchored"] = "anchored"  # anchored: received poses re-anchor the decoder; style: the paper
    # anchored: every received pose re-anchors the decoder, which continues the motion from the last style while
    # frames are lost; style: the paper, motion from the style alone.
    # Anchored is the default because the robot executes the operator's motion more closely with it at every loss
    # rate (`plbm-lab follow`, held-out Bandai takes: raw MSE 2-3x lower, half the lag; README "Decoding modes")


@dataclass(frozen=True)
class PipelineConfig:
    """The robot's rate, seed and safety limits, and what its brain and search may do: every value has this owner."""

    tick_hz: float = 30.0  # brain and control rate [Hz]; the watchdog's times stay in seconds at any rate
    seed: int = 0  # the collision search's random numbers (and the robot's synthetic audience scenario)
    max_joint_speed_rad_s: float = 4.0  # per-tick joint velocity limit on every command
    robot: str = "plbm_bot"  # the robot under robot_server/assets/ whose body the safety model reads
    decoder: DecodingConfig = field(default_factory=DecodingConfig)
    brain: BrainConfig = field(default_factory=BrainConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        require_positive("--tick-hz", self.tick_hz)
        require_positive("--max-joint-speed-rad-s", self.max_joint_speed_rad_s)

    @classmethod
    def offline(cls, *, search: bool = False, learn: bool = False, hold_s: float = FOREVER_S,
                rest_s: float = FOREVER_S, seed: int = 0, search_cfg: SearchConfig | None = None,
                mode: Literal["style", "anchored"] = "style", safety: SafetyConfig | None = None,
                search_after_command: bool = True, follow_correction: bool = True, relax: bool = True
                ) -> PipelineConfig:
        """The experiments' settings: by default no watchdog, no learning, no search, the paper's decoding, and no
        last line on the joints (an experiment that counts contacts asks for the live robot's `SafetyConfig()`)."""
        return cls(seed=seed, decoder=DecodingConfig(mode),
                   brain=replace(BrainConfig(), learn=learn, search=search, hold_s=hold_s, rest_s=rest_s,
                                 search_after_command=search_after_command, follow_correction=follow_correction,
                                 relax=relax),
                   search=search_cfg or SearchConfig(), safety=safety or SafetyConfig(guard=False))


class JointCommand:
    """Limb vectors (18,) -> joint targets (12,): retargeting, the joint limits and the velocity limit, then the last
    line (`JointGuard`) when one is given."""

    def __init__(self, limits: JointLimits, tick_hz: float, max_joint_speed_rad_s: float,
                 initial_q: np.ndarray | None = None, initial_pose: np.ndarray | None = None,
                 guard: JointGuard | None = None) -> None:
        self.retarget = Retargeter(limits)
        start = initial_q if initial_q is not None else self.retarget(initial_pose if initial_pose is not None
                                                                      else np.tile([0.0, -1.0, 0.0], 6))
        self.safety = JointSafety(limits, start, JointSafetyConfig(max_joint_speed_rad_s, tick_hz))
        self.guard = guard
        self.guarded = False  # whether the last line cut the last command
        if guard is not None:  # never start inside the body
            self.safety.last = guard.clear_start(self.safety.last)

    def __call__(self, pose: np.ndarray, head: tuple[float, float] = (0.0, 0.0),
                 measured: np.ndarray | None = None) -> np.ndarray:
        """The joint targets of one tick; `measured`, the robot's joints now, is where the last line checks from."""
        last = self.safety.last.copy()
        q = self.safety(self.retarget(pose, head))
        if self.guard is not None:
            q, self.guarded = self.guard(last, q, measured)
            self.safety.last = q.copy()
        return q


@dataclass
class PipelineOutput:
    """One tick's command: the brain's output and the joint targets sent to the robot."""

    brain: TickOutput
    q: np.ndarray  # joint targets (12,) after the limits and the velocity limit


class Pipeline:
    """The brain and the joint command of one robot."""

    def __init__(self, models: Models, associator: Associator, cfg: PipelineConfig = PipelineConfig(),
                 boundary: Box = DEFAULT_BOUNDARY, limits: JointLimits | None = None,
                 initial_q: np.ndarray | None = None, clock: Callable[[], float] | None = None) -> None:
        self.cfg = cfg
        self.models = models
        anchored = cfg.decoder.mode == "anchored"
        if anchored and models.anchored is None:
            raise ConfigError("--decoder.mode anchored (the default) needs an anchored decoder beside the gesture "
                              "checkpoint (<name>.anchored.decoder.npz, from plbm-train --decoder.mode anchored); "
                              "none was found: train one, or run with --decoder.mode style")
        decoder = models.anchored if anchored and models.anchored is not None else models.decoder
        self.limits = limits or JointLimits.default()
        self.boundary = boundary
        safety = cfg.safety
        body = BodyModel.of_robot(cfg.robot) if safety.model == "body" or safety.guard else None
        compile_kernels(body)  # the first run on a machine compiles them (20-30 s): here, not in a tick
        # the search's projection is in the decoder's frames (`DecoderClock`): the velocity limit a frame at its rate
        self.constraint = (BodyConstraint(body, boundary, self.limits, cfg.max_joint_speed_rad_s / FRAME_HZ, safety)
                           if body is not None and safety.model == "body" else None)
        self.guard = (JointGuard(body, boundary, safety, self.limits, cfg.max_joint_speed_rad_s / cfg.tick_hz)
                      if body is not None and safety.guard else None)
        self.search_cfg = cfg.search.within(1e3 / cfg.tick_hz)  # a replan fits in what the tick leaves of its period
        self.brain = Brain(decoder, associator, boundary, rest_style(models.gesture_encoder), cfg=cfg.brain,
                           search_cfg=self.search_cfg, clock=clock, tick_hz=cfg.tick_hz, seed=cfg.seed,
                           anchored=anchored, constraint=self.constraint)
        self.joints = JointCommand(self.limits, cfg.tick_hz, cfg.max_joint_speed_rad_s, initial_q, self.brain.rest,
                                   guard=self.guard)
        self.head = (0.0, 0.0)  # the neck's target: the operator's head, held and rested like the arms

    def start(self, context_raw: np.ndarray, style: np.ndarray | None = None) -> None:
        """Begin mid-motion (offline experiments): p raw poses as the boundary condition, joints already there."""
        self.brain.start(context_raw, style)
        self.joints = JointCommand(self.limits, self.cfg.tick_hz, self.cfg.max_joint_speed_rad_s,
                                   initial_pose=self.brain.clamp.last_inside, guard=self.guard)

    def step(self, frame: StyleInput | None, audience_z: np.ndarray | None = None,
             measured: np.ndarray | None = None) -> PipelineOutput:
        """`tick`, then `plan`: one whole tick, for callers with no command to send in between (the experiments)."""
        out = self.tick(frame, audience_z, measured)
        searched = self.plan()
        if searched is not None:
            out.brain.search, out.brain.replanned = searched, True
        return out

    def plan(self) -> SearchResult | None:
        """The collision search the last tick left, once its command is out (`Brain.plan`), or None."""
        self._project_from_here()
        return self.brain.plan()

    def _project_from_here(self) -> None:
        if self.constraint is not None:  # the search projects from the joint state the robot is in
            self.constraint.q_now = self.joints.safety.last
            self.constraint.arms = self.joints.retarget.arms

    def tick(self, frame: StyleInput | None, audience_z: np.ndarray | None = None,
             measured: np.ndarray | None = None) -> PipelineOutput:
        """The newest fresh frame (or None), the audience's face style and the robot's joints now (None: where the
        last command put them) -> this tick's command; a collision search it needs waits for `plan`."""
        self._project_from_here()
        out = self.brain.tick(frame, audience_z)
        # a tick without a frame within the hold time holds the head, as it holds (or goes on recalling) the arms
        held = frame is None and out.source != "rest" and self.brain.frame_age_s() <= self.brain.cfg.hold_s
        if (out.source in ("fresh", "recalled") and frame is not None and not frame.decoupled
                and frame.head is not None):
            self.head = frame.head  # a fresh frame's head, also while its arms' gesture is recalled (arms away)
        elif not held and (out.source in ("rest", "recalled") or (frame is not None and frame.decoupled)):
            self.head = (0.0, 0.0)  # the link is gone or the operator decoupled: the head faces ahead
        return PipelineOutput(out, self.joints(out.pose, self.head, measured))
