"""The relaxation of the search's command towards the operator's: each arm as far as its points stay inside the
boundary, or the nearest safe pose of the operator's.

Pure: the brain (`robot_server/brain.py`) runs it each tick after the search's command is decoded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from shared.boundary import Box
from shared.features import ArmGeometry, arm_points, renormalize
from shared.models.decoder import Decoder, DecoderState
from shared.search import count_outside, nearest_inside

if TYPE_CHECKING:
    from robot_server.brain import BrainConfig, DecoderClock

ARMS = (slice(0, 9), slice(9, 18))  # the left and the right arm's three limb vectors
RELAX_GRID = 8  # blends per arm and round of the relaxation


def blend_arms(pose: np.ndarray, free: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Each arm of `pose` moved towards `free` by its weight (0: pose, 1: free), on the unit sphere per limb."""
    out = pose.copy()
    for arm, cols in enumerate(ARMS):
        out[cols] += weights[arm] * (free - pose)[cols]
    return renormalize(out)


class Relaxation:
    """Each arm of the command moved from the search's motion towards the unconstrained one (the operator's styles
    decoded without the search, by a decoder state of its own), or its nearest safe pose (`relax_nearest`), as far
    as its points stay `relax_margin_m` inside the boundary. A blend rises by at most 1 / `relax_return_s` a second,
    so an arm leaves the search's motion smoothly when it is no longer needed."""

    def __init__(self, decoder: Decoder, boundary: Box, geometry: ArmGeometry, cfg: BrainConfig, tick_hz: float,
                 state: DecoderState, clock: DecoderClock) -> None:
        self.dec, self.boundary, self.geometry, self.cfg, self.tick_hz = decoder, boundary, geometry, cfg, tick_hz
        self.free_state = state.copy()  # the decoder run on the operator's styles without the search
        self.free_clock = clock  # ... at the decoder's rate
        self.free_smoothed: np.ndarray | None = None  # ... its low-passed style
        # relax_nearest: the box the nearest pose keeps to, the distance's weights, each arm's last answer, the last
        # relaxed command
        self.box = boundary.shrunk(cfg.relax_margin_m)
        self.weights = 1.0 / decoder.pose_std.std ** 2
        self.starts: list[np.ndarray | None] = [None, None]
        self.last: np.ndarray | None = None
        self.weight = np.ones(2)  # each arm's blend from the search's pose (0) to the unconstrained (1)

    def restart(self, state: DecoderState, style: np.ndarray | None) -> None:
        """Begin mid-motion from the decoder's `state`, with `style` as the low-passed style when given."""
        self.free_state = state.copy()
        self.free_clock.reset()
        if style is not None:
            self.free_smoothed = style

    def __call__(self, pose: np.ndarray, free_style: np.ndarray, tau_s: float,
                 low_pass: Callable[[np.ndarray | None, np.ndarray, float], np.ndarray]) -> np.ndarray:
        """The search's `pose` (18,) relaxed towards the unconstrained decoder's, which this tick steps on the
        operator's `free_style` through `low_pass` with time constant `tau_s`. The blend per arm is the largest of a
        grid, then of a finer one, with no point outside. The body, the table and the executed motion are the last
        line's, which checks this command from the measured joints (a second check here cost a MuJoCo query a tick
        and held the arms back further)."""
        free_style = self.free_smoothed = low_pass(self.free_smoothed, free_style, tau_s)
        free = self.free_clock.tick(lambda: self.dec.pose_std.invert(self.dec.step(self.free_state, free_style)))
        if self.cfg.relax_nearest:
            free = self.nearest(free)

        def outside(poses: np.ndarray) -> np.ndarray:  # the paper's test, with the margin: decoded points outside
            return count_outside(poses, self.box, self.geometry)

        step = 1.0 / (self.tick_hz * self.cfg.relax_return_s)
        caps = np.minimum(1.0, self.weight + step)
        if np.all(caps >= 1.0) and outside(free[None, None])[0] == 0:
            self.weight[:] = 1.0
            self.last = free
            return free
        lo, hi = np.zeros(2), caps
        for _ in range(2):  # each arm on a grid (the other at the search's pose), then on a finer one
            alphas = np.linspace(lo, hi, RELAX_GRID)  # (grid, arm)
            cands = np.repeat(pose[None, None], RELAX_GRID, 0).repeat(2, 1)  # (grid, arm, 18)
            for arm, cols in enumerate(ARMS):
                cands[:, arm, cols] += alphas[:, arm, None] * (free - pose)[cols]
            clear = outside(renormalize(cands).reshape(-1, 1, 18)).reshape(RELAX_GRID, 2) == 0
            for arm in range(2):
                k = np.flatnonzero(clear[:, arm])
                if len(k):
                    lo[arm] = alphas[k[-1], arm]
                    hi[arm] = alphas[min(k[-1] + 1, RELAX_GRID - 1), arm]
                else:
                    hi[arm] = alphas[1, arm]
        out = blend_arms(pose, free, lo)
        if np.any(lo > 0) and outside(out[None, None])[0] > 0:  # the arms together collide: the one
            lo[int(np.argmin(lo))] = 0.0  # that moved less goes back to the search's pose, then both if need be
            out = blend_arms(pose, free, lo)
            if outside(out[None, None])[0] > 0:
                lo[:] = 0.0
                out = pose
        self.weight[:] = lo
        self.last = out
        return out

    def nearest(self, free: np.ndarray) -> np.ndarray:
        """The relaxation's target (18,): each arm whose points come within `relax_margin_m` of the boundary moved
        to the nearest pose whose points are that far inside, found for the unconstrained pose drawn towards the
        last command (`relax_inertia`). An arm the solver fails on keeps the unconstrained pose (the blend then
        stops at the boundary, as without this)."""
        out = free.copy()
        pts = arm_points(free, self.geometry)[:, 1:]
        outside: np.ndarray = np.asarray(self.box.outside(pts).any(axis=(1, 2)))
        k = self.cfg.relax_inertia
        for arm, cols in enumerate(ARMS):
            if not outside[arm]:
                self.starts[arm] = None
                continue
            last = self.last
            target = free[cols] if last is None else (free[cols] + k * last[cols]) / (1 + k)
            x = nearest_inside(target, arm, self.boundary, self.geometry, self.weights[cols],
                               self.cfg.relax_margin_m, start=self.starts[arm])
            if x is not None:
                out[cols] = x
            self.starts[arm] = x  # the next tick's solve starts here: it stays on this branch
        return out
