"""A sensor's glitches on the arms: a tracked joint that jumps where no arm can be for a frame (a Kinect wrist that
snaps to the other hand or the head, a camera tracker's landmark on the wrong limb) is not taken as the operator's."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from shared.errors import ConfigError, require_positive
from shared.skeleton import ARM_CHAINS, INDEX, NUM_JOINTS


@dataclass(frozen=True)
class GlitchConfig:
    """What no arm does between two frames, in metres for an adult whose upper arm and forearm come to `ARM_M` (a
    skeleton in other units, millimetres, or of a smaller person is measured by its own arms). The defaults sit
    above every real motion measured: the Bandai actors' 343 clips (their fastest hand 0.244 m in a 30 Hz frame,
    7.3 m/s), the two Kinect captures (0.093) and the committed video (0.136); and above the bone lengths' spread there
    (their largest departure from a bone's median 0.096 m, MediaPipe's forearm in depth)."""

    enabled: bool = True  # off: every joint the tracker sees is taken
    speed_m_s: float = 8.0  # a joint farther from where it was last taken (relative to the shoulders) than this
    # speed for the time since, plus `slack_m`, is a glitch: 0.287 m at 30 Hz
    slack_m: float = 0.02  # ... a tracker's jitter on top of the motion
    frame_s: float = 1.0 / 30.0  # the time since counts as at least this, so frames that arrive together pass
    # (a burst off a link, a replayed recording: each is taken as a frame apart)
    bone_m: float = 0.12  # a bone longer or shorter than its running length by more than this ...
    bone_share: float = 0.6  # ... and this share of it is a glitch
    max_frames: int = 2  # a joint is rejected at most this many frames in a row, then taken at its new place
    # (a real motion faster than the rest, or a new person, is not fought longer: 67 ms at 30 Hz)
    bone_rate: float = 0.05  # a bone's running length moves this share of the way to each taken length

    def __post_init__(self) -> None:
        flag = "--tracker.mapping.glitch."
        for name in ("speed_m_s", "frame_s", "bone_m", "bone_share"):
            require_positive(flag + name.replace("_", "-"), getattr(self, name))
        if not self.slack_m >= 0:
            raise ConfigError(f"{flag}slack-m must be at least 0 m, got {self.slack_m:g}")
        if self.max_frames < 1:
            raise ConfigError(f"{flag}max-frames must be at least 1 (--tracker.mapping.glitch.no-enabled turns the "
                              f"gate off), got {self.max_frames}")
        if not 0 < self.bone_rate <= 1:
            raise ConfigError(f"{flag}bone-rate must be in (0, 1], got {self.bone_rate:g}")


ARM_M = 0.47  # an adult's upper arm and forearm [m] (the Kinect captures' 0.46-0.47, the video's 0.485, the Bandai
# actors' 0.466: the shoulders' width is no measure, the skeletons place the shoulder joints 0.20-0.35 m apart)


class GlitchGate:
    """Frame by frame, which of the arm joints a tracker says it sees are to be believed: a joint is rejected when it
    is farther from where it was last taken (relative to the shoulders' centre) than `speed_m_s` allows for the time
    since, or when its bone to the joint before it on the arm is off that bone's running length by more than
    `bone_m` and `bone_share` of it. A rejected joint and the joints after it on its arm count as not seen for that
    frame (the hold then keeps them where they were); a joint is rejected at most `max_frames` frames in a row, then
    taken again from where it is."""

    def __init__(self, cfg: GlitchConfig = GlitchConfig()) -> None:
        self.cfg = cfg
        self._last = np.full((NUM_JOINTS, 3), np.nan)  # where each arm joint was last taken, from the shoulders' centre
        self._last_s = np.full(NUM_JOINTS, -np.inf)
        self._bone = np.full(NUM_JOINTS, np.nan)  # the running length of the bone that ends at each joint
        self._streak = np.zeros(NUM_JOINTS, dtype=np.int64)  # frames in a row each joint was rejected
        self.rejected = 0  # joint readings rejected so far

    def __call__(self, joints: np.ndarray, seen: np.ndarray, t_s: float) -> np.ndarray:
        """One frame's joints (20, 3) (any length unit: the gate measures by the arms) at `t_s` [s] and which the
        tracker `seen` (20,) -> which of them to believe (20,)."""
        cfg = self.cfg
        seen = np.asarray(seen, dtype=bool) & np.isfinite(joints).all(axis=1)
        out = seen.copy()
        origin = joints[INDEX["ShoulderCenter"]]
        if not np.isfinite(origin).all():
            return out
        arms = [self._bone[c[1]] + self._bone[c[2]] for c in ARM_CHAINS]  # the arms' running lengths so far
        known = [a for a in arms if np.isfinite(a) and a > 0]
        unit = float(np.mean(known)) / ARM_M if known else np.nan  # the skeleton's length unit per adult metre
        for chain in ARM_CHAINS:
            broken = False  # a joint before this one on the arm was rejected in this frame
            for parent, j in pairwise(chain):
                if not seen[j]:
                    continue
                offset = joints[j] - origin
                length = float(np.linalg.norm(joints[j] - joints[parent])) if seen[parent] else np.nan
                bad = broken
                if not bad and np.isfinite(unit) and np.isfinite(self._last[j]).all():
                    allowed = unit * (cfg.speed_m_s * max(t_s - self._last_s[j], cfg.frame_s) + cfg.slack_m)
                    bad = float(np.linalg.norm(offset - self._last[j])) > allowed
                ref = self._bone[j]
                if not bad and np.isfinite(unit) and np.isfinite(length) and np.isfinite(ref) and out[parent]:
                    bad = abs(length - ref) > max(unit * cfg.bone_m, cfg.bone_share * ref)
                if bad and self._streak[j] < cfg.max_frames:
                    self._streak[j] += 1
                    self.rejected += 1
                    out[j], broken = False, True
                    continue
                self._streak[j] = 0
                self._last[j], self._last_s[j] = offset, t_s
                if np.isfinite(length):
                    self._bone[j] = length if not np.isfinite(ref) or bad else ref + cfg.bone_rate * (length - ref)
        return out
