"""Safety on every command (DESIGN §7): joint limits and a per-tick joint-velocity limit; the body-aware constraint
the collision search keeps the motion clear of; and the last line on the executed command, which never lets a joint
target bring an arm into the robot's body, the table or out of the boundary."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from robot_server.body import BodyModel
from robot_server.retarget import JointLimits, Retargeter, retarget_batch
from shared.boundary import Box
from shared.compiled import compiled
from shared.models.rollout_kernel import compile_rollout
from shared.search import Constraint, PointBox


@dataclass(frozen=True)
class JointSafetyConfig:
    """How fast a joint target may move."""

    max_joint_speed_rad_s: float = 4.0
    tick_hz: float = 30.0


@dataclass(frozen=True)
class SafetyConfig:
    """What the search keeps the motion clear of, and the last line on the executed command."""

    model: Literal["body", "box"] = "body"  # body: capsules vs the robot's body, table and boundary; box: the paper's
    margin_m: float = 0.02  # the search keeps every arm capsule this far from everything it may touch
    check_every: int = 4  # the search checks every n-th projected frame (and the last) against the body
    guard: bool = True  # the last line: a joint step that would bring an arm into contact is cut short
    guard_margin_m: float = 0.01  # the last line keeps the arms this far from the body and the table
    guard_box_margin_m: float = 0.02  # ... and the joint targets this far inside the boundary (fast arms overshoot)
    guard_steps: int = 4  # points checked along each tick's joint step


class JointSafety:
    """Clips each target to the joint limits and to at most max speed x tick period from the last target."""

    def __init__(self, limits: JointLimits, initial: np.ndarray, cfg: JointSafetyConfig = JointSafetyConfig()) -> None:
        self.limits = limits
        self.cfg = cfg
        self.last = np.clip(np.asarray(initial, dtype=np.float64), limits.lower, limits.upper)
        self.limited = 0  # ticks on which the velocity limit cut a target

    @property
    def step_rad(self) -> float:
        """The largest joint step per tick."""
        return self.cfg.max_joint_speed_rad_s / self.cfg.tick_hz

    def __call__(self, target: np.ndarray) -> np.ndarray:
        """The safe target for this tick."""
        step = self.step_rad
        q = np.clip(np.nan_to_num(np.asarray(target, dtype=np.float64), nan=0.0), self.limits.lower, self.limits.upper)
        cut = np.clip(q, self.last - step, self.last + step)
        self.limited += int(not np.allclose(cut, q))
        self.last = cut
        return cut.copy()


@compiled
def velocity_limited(q: np.ndarray, start: np.ndarray, step: float) -> np.ndarray:
    """Joint trajectories (M, H, 12) as the velocity limit lets them run from `start` (12,)."""
    out = np.empty_like(q)
    for i in range(q.shape[0]):
        for j in range(q.shape[2]):
            prev = start[j]
            for h in range(q.shape[1]):
                prev = min(max(q[i, h, j], prev - step), prev + step)
                out[i, h, j] = prev
    return out


def compile_kernels(body: BodyModel | None = None) -> None:
    """Run each compiled kernel of the safety path and the decoder's rollout once on a small input: the first run on
    a machine compiles them (20-30 s, cached beside the source), later runs load them (about 1 s). `make` does it at
    install, and the pipeline at its construction, so no tick ever waits for a compiler."""
    body = body or BodyModel.of_robot()
    limits = JointLimits.default()
    body.evaluate(np.zeros((2, len(limits.lower))), exact=False)
    hanging = np.tile([0.0, -1.0, 0.0], 6)
    retarget_batch(np.stack([hanging, hanging]), limits)
    Retargeter(limits)(hanging)
    velocity_limited(np.zeros((1, 2, len(limits.lower))), np.zeros(len(limits.lower)), 0.1)
    compile_rollout()


def outside_box(points: np.ndarray, box: Box) -> np.ndarray:
    """(point, axis) values outside a box per configuration (eq. 32): points (N, ..., 3) -> (N,)."""
    return np.count_nonzero(box.outside(points.reshape(len(points), -1, 3)), axis=(1, 2))


class BodyConstraint(Constraint):
    """The search's constraint on the motion the robot will execute: each candidate's projection is retargeted, the
    joint limits and the velocity limit are applied from the current joint state, and the arms' capsules are checked
    against the robot's body and the table (with a margin), and their points against the boundary; the paper's
    points-in-box test on the decoded limb vectors is kept beside it."""

    def __init__(self, body: BodyModel, boundary: Box, limits: JointLimits, step_rad: float,
                 cfg: SafetyConfig = SafetyConfig(), points: PointBox | None = None) -> None:
        self.body, self.boundary, self.limits, self.step_rad, self.cfg = body, boundary, limits, step_rad, cfg
        self.points = points or PointBox(boundary, margin_m=cfg.margin_m)
        self.q_now = np.zeros(len(limits.lower))  # the joint state the projection starts from (set every tick)
        self.yaw: tuple[float, float] = (0.0, 0.0)

    def executed(self, poses_raw: np.ndarray) -> np.ndarray:
        """The checked frames' joint targets (M, H', 12) of projections (M, H, 18), as the robot would run them."""
        m, h = poses_raw.shape[:2]
        q = retarget_batch(poses_raw.reshape(-1, 18), self.limits, self.yaw, head=self.q_now[:2]).reshape(m, h, -1)
        q = velocity_limited(q, self.q_now, self.step_rad)
        frames = np.unique(np.r_[np.arange(self.cfg.check_every - 1, h, self.cfg.check_every), h - 1])
        return q[:, frames]

    def _scores(self, poses_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = self.executed(poses_raw)
        m, hh = q.shape[:2]
        d, pts = self.body.evaluate(q.reshape(m * hh, -1))
        return d.reshape(m, hh, -1), outside_box(pts, self.boundary).reshape(m, hh).sum(axis=1)

    def scores(self, poses_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (16)'s C and the violations, from one evaluation. C: the paper's points outside the shrunk box, plus
        per (pair, checked frame) nearer than the margin 1 and the intrusion into the margin in margins (deeper is
        worse), plus the executed points outside the box. Violations: decoded and executed points outside the box
        and (pair, checked frame) contacts (clearance below 0)."""
        d, box = self._scores(poses_raw)
        m = self.cfg.margin_m
        body = np.sum(np.where(d < m, 1.0 + (m - d) / m, 0.0), axis=(1, 2))
        points_cost, points_count = self.points.scores(poses_raw)
        return points_cost + body + box, points_count + np.count_nonzero(d < 0.0, axis=(1, 2)) + box

    def cost(self, poses_raw: np.ndarray) -> np.ndarray:
        """Eq. (16)'s C (see `scores`)."""
        return self.scores(poses_raw)[0]

    def count(self, poses_raw: np.ndarray) -> np.ndarray:
        """The violations (see `scores`)."""
        return self.scores(poses_raw)[1]


class JointGuard:
    """The last line on the executed command: the step from the last joint target to this tick's is cut short where
    it would bring an arm nearer than the margin to the body or the table, or a point out of the boundary. From a
    configuration already nearer than the margin (a recording that starts with an arm against the body, a push), a
    step is taken only if it gains clearance; otherwise the arms back out along the clearance's gradient, within the
    joint limits and the velocity limit."""

    def __init__(self, body: BodyModel, boundary: Box, cfg: SafetyConfig = SafetyConfig(),
                 limits: JointLimits | None = None, step_rad: float = 4.0 / 30.0) -> None:
        self.body, self.cfg = body, cfg
        m = cfg.guard_box_margin_m
        self.boundary = Box(tuple(v + m for v in boundary.lower_m), tuple(v - m for v in boundary.upper_m))  # type: ignore[arg-type]
        self.limits = limits or JointLimits.default()
        self.step_rad = step_rad
        self.fractions = np.linspace(0.0, 1.0, cfg.guard_steps + 1)
        self.cut = 0  # ticks on which the guard shortened a step
        self.escapes = 0  # ticks on which it backed an arm out instead
        self.min_clearance_m = np.inf

    def __call__(self, last: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, bool]:
        """The guarded target and whether it was changed.

        From a configuration clear of everything by more than the step can sweep (`BodyModel.sweep_m`), the whole
        step is clear without checking it: one query instead of one per checked point."""
        margin = self.cfg.guard_margin_m
        d0, p0 = self.body.evaluate(last[None])
        worst0 = float(d0.min())
        sweep = self.body.sweep_m(target - last)
        if worst0 - sweep >= margin and self._depth(p0[0]) > sweep:
            self.min_clearance_m = min(self.min_clearance_m, worst0)
            return target, False
        qs = last + self.fractions[:, None] * (target - last)
        d, pts = self.body.evaluate(qs[1:])
        d, pts = np.concatenate([d0, d]), np.concatenate([p0, pts])
        worst = d.min(axis=1)
        out = outside_box(pts, self.boundary)
        if worst[0] < margin:  # already too near: only a step that gains clearance, else back out
            if worst[-1] > worst[0] + 1e-4 and out[-1] <= out[0]:
                self.min_clearance_m = min(self.min_clearance_m, float(worst[-1]))
                return target, False
            self.cut += 1
            self.escapes += 1
            return self._escape(last, float(worst[0])), True
        ok = (worst >= margin) & (out <= out[0])
        k = int(np.argmin(ok[1:])) if not ok[1:].all() else len(ok) - 1  # leading clear steps
        self.min_clearance_m = min(self.min_clearance_m, float(worst[k]))
        if k == len(ok) - 1:
            return target, False
        self.cut += 1
        return qs[k].copy(), True

    def _depth(self, points: np.ndarray) -> float:
        """How far the nearest of the points (..., 3) is inside the guard's box [m] (negative: outside)."""
        p = points.reshape(-1, 3)
        return float(min((p - np.asarray(self.boundary.lower_m)).min(), (np.asarray(self.boundary.upper_m) - p).min()))

    def clear_start(self, q: np.ndarray, max_steps: int = 60) -> np.ndarray:
        """A starting configuration clear of the body: q itself, or q backed out step by step (an offline run that
        begins in a recorded pose with an arm against the body; the live robot starts at home)."""
        q = np.asarray(q, dtype=np.float64).copy()
        for _ in range(max_steps):
            worst = float(self.body.evaluate(q[None], exact=True)[0].min())
            if worst >= self.cfg.guard_margin_m:
                break
            q = self._escape(q, worst)
        return q

    def _escape(self, q: np.ndarray, worst: float, h: float = 0.02) -> np.ndarray:
        """One velocity-limited step of the arm joints up the gradient of the smallest clearance."""
        arm = np.arange(2, len(q))  # the neck stays where it is
        probes = np.repeat(q[None], len(arm), axis=0)
        probes[np.arange(len(arm)), arm] += h
        gained = self.body.evaluate(probes, exact=True)[0].min(axis=1) - worst
        step = np.zeros_like(q)
        if np.max(np.abs(gained)) > 1e-9:
            step[arm] = self.step_rad * gained / np.max(np.abs(gained))
        return np.clip(q + step, self.limits.lower, self.limits.upper)
