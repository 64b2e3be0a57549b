"""Joint-level safety on every command: joint limits and a per-tick joint-velocity limit (DESIGN §7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_server.retarget import JointLimits


@dataclass(frozen=True)
class JointSafetyConfig:
    """How fast a joint target may move."""

    max_joint_speed_rad_s: float = 4.0
    tick_hz: float = 30.0


class JointSafety:
    """Clips each target to the joint limits and to at most max speed x tick period from the last target."""

    def __init__(self, limits: JointLimits, initial: np.ndarray, cfg: JointSafetyConfig = JointSafetyConfig()) -> None:
        self.limits = limits
        self.cfg = cfg
        self.last = np.clip(np.asarray(initial, dtype=np.float64), limits.lower, limits.upper)
        self.limited = 0  # ticks on which the velocity limit cut a target

    def __call__(self, target: np.ndarray) -> np.ndarray:
        """The safe target for this tick."""
        step = self.cfg.max_joint_speed_rad_s / self.cfg.tick_hz
        q = np.clip(np.nan_to_num(np.asarray(target, dtype=np.float64), nan=0.0), self.limits.lower, self.limits.upper)
        cut = np.clip(q, self.last - step, self.last + step)
        self.limited += int(not np.allclose(cut, q))
        self.last = cut
        return cut.copy()
