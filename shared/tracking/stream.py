"""A tracker's landmarks frame by frame as what the operator sends: the skeleton with briefly held joints and arms
out of view at rest, one person kept, the face's 68 points and the head's filtered yaw and pitch. Pure: landmarks
and times in, a `Tracked` out."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.data.synth_gestures import rest_pose
from shared.errors import PlbmError
from shared.features import limb_vectors, slerp, torso_frames
from shared.skeleton import ARM_CHAINS, INDEX, NUM_JOINTS
from shared.tracking.glitch import GlitchConfig, GlitchGate
from shared.tracking.landmarks import (
    HIP_L,
    HIP_R,
    Landmarks,
    face_68,
    face_forward,
    hand_direction,
    head_angles,
    pose_head_forward,
    skeleton_from_pose,
    torso_axes_camera,
)

_TORSO = [INDEX["ShoulderLeft"], INDEX["ShoulderRight"], INDEX["HipCenter"]]  # the torso frame's joints
_ARMS = [list(chain[1:]) for chain in ARM_CHAINS]  # each arm's elbow, wrist and hand tip (its shoulder is the torso's)
ARM_SIDES = ("left", "right")
LIMB_M = (0.28, 0.25, 0.08)  # an adult's upper arm, forearm and hand [m], for an arm not seen yet


@dataclass(frozen=True)
class TrackingConfig:
    """How landmarks become frames: visibility, holding, keeping one person, the head."""

    min_visibility: float = 0.5  # a pose landmark less visible than this is not seen
    hold_s: float = 0.3  # an unseen joint keeps its place (relative to the shoulders) this long, then its arm rests
    arm_rest_s: float = 0.5  # an arm out of view past the hold glides to the rest pose (hanging) over this time [s]
    switch_m: float = 0.25  # a person whose hips appear this far (in image widths) from the tracked one's...
    switch_after_s: float = 1.0  # ...is taken only after the tracked one has been gone this long
    face_match: float = 0.6  # a face is the tracked person's within this many face widths of the pose's nose
    head_min_cutoff_hz: float = 1.0  # the One Euro filter on yaw and pitch (Casiez et al. 2012): the cutoff at rest...
    head_beta: float = 0.3  # ...and how fast it opens with speed [1/rad]
    head_neutral_s: float = 1.0  # the head's median pitch over this first time is its rest (the camera's height)
    head_neutral_max_rad: float = 0.35  # a bigger rest pitch is not believed (the operator was looking away)
    glitch: GlitchConfig = GlitchConfig()  # an arm joint a sensor's glitch put where no arm can be is not seen


class OneEuro:
    """The One Euro filter of Casiez, Roussel and Vogel (CHI 2012), the trackers' standard: low lag when moving, little
    jitter at rest. One value per call with its time."""

    def __init__(self, min_cutoff_hz: float, beta: float, d_cutoff_hz: float = 1.0) -> None:
        self.min_cutoff_hz, self.beta, self.d_cutoff_hz = min_cutoff_hz, beta, d_cutoff_hz
        self.x: float | None = None
        self.dx = 0.0
        self.t_s = 0.0

    @staticmethod
    def _alpha(cutoff_hz: float, dt_s: float) -> float:
        tau = 1.0 / (2 * math.pi * cutoff_hz)
        return 1.0 / (1.0 + tau / dt_s)

    def __call__(self, x: float, t_s: float) -> float:
        """The filtered value at `t_s` [s]."""
        if self.x is None or t_s <= self.t_s:
            self.x, self.t_s = x, t_s
            return x
        dt = t_s - self.t_s
        a_d = self._alpha(self.d_cutoff_hz, dt)
        self.dx = a_d * (x - self.x) / dt + (1 - a_d) * self.dx
        a = self._alpha(self.min_cutoff_hz + self.beta * abs(self.dx), dt)
        self.x = a * x + (1 - a) * self.x
        self.t_s = t_s
        return self.x

    def reset(self) -> None:
        """Forget the past (after the person was lost)."""
        self.x = None
        self.dx = 0.0


@dataclass
class Tracked:
    """One frame as the operator uses it."""

    joints: np.ndarray  # (20, 3) canonical skeleton [m, y up]; NaN where untracked
    features: np.ndarray | None  # (18,) limb vectors, None when a joint they need is untracked
    face: np.ndarray | None  # (68, 2) [pixels]
    head: tuple[float, float] | None  # yaw, pitch [rad] relative to the torso, filtered; None when unknown
    held: int  # joints carried from an earlier frame
    resting: tuple[str, ...] = ()  # the arms ("left", "right") out of view, sent at (or gliding to) the rest pose


@dataclass
class TrackingStats:
    """What the tracker saw."""

    frames: int = 0
    tracked: int = 0  # frames with features
    no_person: int = 0
    held_joints: int = 0  # joint-frames filled from an earlier frame
    untracked: int = 0  # frames with a person but a shoulder unseen too long
    arms_resting: int = 0  # arm-frames of an arm out of view, sent at rest
    switches_refused: int = 0  # frames of another person refused while the tracked one may come back
    faces: int = 0  # frames with the tracked person's face
    faces_refused: int = 0  # faces that were not the tracked person's

    def as_dict(self) -> dict[str, int | float]:
        """The counters, and the tracked fraction."""
        return {"frames": self.frames, "tracked": self.tracked,
                "tracked_frac": round(self.tracked / max(self.frames, 1), 4),
                "no_person": self.no_person, "untracked": self.untracked, "held_joints": self.held_joints,
                "arms_resting_frac": round(self.arms_resting / max(2 * self.tracked, 1), 4),
                "switches_refused": self.switches_refused, "face_frac": round(self.faces / max(self.frames, 1), 4),
                "faces_refused": self.faces_refused}


@dataclass
class Kept:
    """One frame's skeleton after `SkeletonHold`."""

    joints: np.ndarray  # (20, 3): seen joints, held ones, arms out of view at rest; NaN where none of these
    features: np.ndarray | None  # (18,) limb vectors; None without both shoulders and the hip centre
    held: int  # joints carried from an earlier frame
    resting: tuple[str, ...]  # the arms out of view, at (or gliding to) the rest pose; () when `features` is None


class SkeletonHold:
    """What any tracker's joints become frame by frame, seen or not: an arm joint a glitch put where no arm can be
    counts as unseen (`GlitchGate`); an unseen joint keeps its place relative to the shoulders for `hold_s`; past it,
    its arm glides to the rest pose over `arm_rest_s`, at its last lengths, and stays there until the arm is seen
    again; without both shoulders (and the hip centre) the frame has no features."""

    def __init__(self, hold_s: float, arm_rest_s: float, glitch: GlitchConfig | None = None) -> None:
        self.hold_s, self.arm_rest_s = hold_s, arm_rest_s
        glitch = glitch or GlitchConfig()
        self.gate = GlitchGate(glitch) if glitch.enabled else None  # a joint a glitch put there counts as unseen
        self._offsets = np.full((NUM_JOINTS, 3), np.nan)  # last seen place of each joint, relative to the shoulders
        self._seen_s = np.full(NUM_JOINTS, -np.inf)
        self._rest = rest_pose().reshape(2, 3, 3)  # each arm's limbs' rest directions, torso frame
        self._arm_dirs = self._rest.copy()  # each arm's limbs' directions when it was last tracked, torso frame
        self._arm_m = np.tile(LIMB_M, (2, 1))  # ... and their lengths [m]
        self._arm_gone_s: list[float | None] = [None, None]  # when each arm's hold ran out (None: it is tracked)

    def __call__(self, joints: np.ndarray, seen: np.ndarray, t_s: float) -> Kept:
        """One frame's canonical joints (20, 3) (unseen ones may hold anything), which are `seen` (20,), at `t_s`."""
        joints = np.array(joints, dtype=np.float64)
        seen = np.asarray(seen, dtype=bool) & np.isfinite(joints).all(axis=1)
        if self.gate is not None:
            seen = self.gate(joints, seen, t_s)
        origin = joints[INDEX["ShoulderCenter"]]
        placed = bool(np.isfinite(origin).all())  # the shoulders' centre, the frame the held joints are kept in
        if placed:
            self._offsets[seen] = joints[seen] - origin
            self._seen_s[seen] = t_s
        unseen = ~seen
        fresh = unseen & (t_s - self._seen_s <= self.hold_s) & placed & np.isfinite(self._offsets).all(axis=1)
        joints[fresh] = origin + self._offsets[fresh]
        joints[unseen & ~fresh] = np.nan
        held = int(fresh.sum())
        features = None
        resting: tuple[str, ...] = ()
        if np.isfinite(joints[_TORSO]).all():
            try:
                resting = self._rest_arms(joints, t_s)
                features = limb_vectors(joints[None])[0]
            except PlbmError:  # a degenerate skeleton (a limb of zero length) is no frame
                features = None
        if features is not None and not np.isfinite(features).all():  # positions so large their lengths overflow
            features = None
        if features is not None:
            for a, side in enumerate(ARM_SIDES):
                if side not in resting:  # where it goes from when it leaves the picture
                    self._arm_dirs[a] = features[9 * a : 9 * a + 9].reshape(3, 3)
                    self._arm_m[a] = np.linalg.norm(np.diff(joints[[ARM_CHAINS[a][0], *_ARMS[a]]], axis=0), axis=1)
        return Kept(joints, features, held, resting if features is not None else ())

    @property
    def glitches(self) -> int:
        """Arm joint readings the glitch gate did not believe so far."""
        return 0 if self.gate is None else self.gate.rejected

    def _rest_arms(self, joints: np.ndarray, t_s: float) -> tuple[str, ...]:
        """Each arm with a joint unseen past the hold (out of the picture: a webcam at a desk sees the head and the
        shoulders, an arm when it is raised) placed, in `joints`, along its directions when last tracked gliding to
        the rest pose's over `arm_rest_s`, at its last lengths; the sides of those arms."""
        resting = []
        _, axes = torso_frames(joints[None])
        for a, side in enumerate(ARM_SIDES):
            if np.isfinite(joints[_ARMS[a]]).all():
                self._arm_gone_s[a] = None
                continue
            gone_s = self._arm_gone_s[a]
            if gone_s is None:
                gone_s = self._arm_gone_s[a] = t_s
            u = float(np.clip((t_s - gone_s) / max(self.arm_rest_s, 1e-9), 0.0, 1.0))
            start, rest = self._rest.copy(), self._rest.copy()
            start[a] = self._arm_dirs[a]
            dirs = slerp(start.ravel(), rest.ravel(), u * u * (3 - 2 * u)).reshape(2, 3, 3)[a] @ axes[0]
            joints[_ARMS[a]] = joints[ARM_CHAINS[a][0]] + np.cumsum(self._arm_m[a][:, None] * dirs, axis=0)
            resting.append(side)
        return tuple(resting)


class SkeletonTracker:
    """Landmarks of successive images -> `Tracked` frames of one person."""

    def __init__(self, cfg: TrackingConfig = TrackingConfig()) -> None:
        self.cfg = cfg
        self.stats = TrackingStats()
        self.hold = SkeletonHold(cfg.hold_s, cfg.arm_rest_s, cfg.glitch)
        self._person_xy: np.ndarray | None = None  # where the tracked person's hips were in the image (normalized)
        self._person_s = -np.inf
        self._yaw = OneEuro(cfg.head_min_cutoff_hz, cfg.head_beta)
        self._pitch = OneEuro(cfg.head_min_cutoff_hz, cfg.head_beta)
        self._start_s: float | None = None
        self._pitches: list[float] = []
        self.pitch_neutral_rad = 0.0

    def _same_person(self, lm: Landmarks, t_s: float) -> bool:
        if lm.pose_image is None:
            return True
        xy = 0.5 * (lm.pose_image[HIP_L, :2] + lm.pose_image[HIP_R, :2]) * np.array([1.0, lm.height / lm.width])
        if (self._person_xy is not None and t_s - self._person_s < self.cfg.switch_after_s
                and float(np.linalg.norm(xy - self._person_xy)) > self.cfg.switch_m):
            return False
        self._person_xy, self._person_s = xy, t_s
        return True

    def _face_is_theirs(self, lm: Landmarks) -> bool:
        if lm.face is None or lm.pose_image is None:
            return lm.face is not None
        scale = np.array([lm.width, lm.height], dtype=np.float64)
        pts = lm.face[:, :2] * scale
        width = float(np.ptp(pts[:, 0]))
        nose = lm.pose_image[0, :2] * scale
        return float(np.linalg.norm(pts.mean(axis=0) - nose)) <= self.cfg.face_match * max(width, 1.0)

    def __call__(self, lm: Landmarks, t_s: float) -> Tracked | None:
        """One image's landmarks at `t_s` [s]; None when no person (of ours) is in view."""
        self.stats.frames += 1
        if lm.pose_world is None:
            self.stats.no_person += 1
            self._lose()
            return None
        if not self._same_person(lm, t_s):
            self.stats.switches_refused += 1
            return None
        hands = tuple(None if h is None else hand_direction(h, lm.width, lm.height) for h in (lm.hand_left,
                                                                                            lm.hand_right))
        joints, seen = skeleton_from_pose(lm.pose_world, (hands[0], hands[1]), self.cfg.min_visibility)
        kept = self.hold(joints, seen, t_s)
        self.stats.held_joints += kept.held
        if kept.features is None:
            self.stats.untracked += 1
        else:
            self.stats.tracked += 1
            self.stats.arms_resting += len(kept.resting)
        face = None
        forward = None
        if self._face_is_theirs(lm):
            assert lm.face is not None
            face = face_68(lm.face, lm.width, lm.height)
            self.stats.faces += 1
            forward = face_forward(lm.face, lm.width, lm.height)
        elif lm.face is not None:
            self.stats.faces_refused += 1
        if forward is None and seen[INDEX["Head"]]:
            forward = pose_head_forward(lm.pose_world)
        head = None if forward is None else self._head(forward, lm.pose_world, t_s)
        return Tracked(kept.joints, kept.features, face, head, kept.held, kept.resting)

    def _head(self, forward: np.ndarray, world: np.ndarray, t_s: float) -> tuple[float, float]:
        yaw, pitch = head_angles(forward, torso_axes_camera(world))
        if self._start_s is None:
            self._start_s = t_s
        if t_s - self._start_s <= self.cfg.head_neutral_s:
            self._pitches.append(pitch)
            neutral = float(np.median(self._pitches))
            self.pitch_neutral_rad = neutral if abs(neutral) <= self.cfg.head_neutral_max_rad else 0.0
        return self._yaw(yaw, t_s), self._pitch(pitch - self.pitch_neutral_rad, t_s)

    def _lose(self) -> None:
        self._yaw.reset()
        self._pitch.reset()
