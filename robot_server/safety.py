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
from shared.nearest_kernel import compile_nearest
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
    guard_steps: int = 4  # the last line checks this many points along each path and cuts a step into as many parts
    guard_mode: Literal["slide", "cut"] = "slide"  # how the last line shortens a step it stops: slide or cut
    # slide: each arm's step loses only its part into the limit it meets (the arm glides along the body, the table
    # or the boundary; an arm that meets none moves on); cut: the whole step of both arms is shortened (until
    # 2026-12-18)


SLIDE_BUFFER_M = 0.01  # a sliding arm aims this far beyond the last line's margin: its linearization errs, and the
# arm coasts on past its target's path (the servo's momentum). 2 mm let a waving arm's executed hand 2.1 cm past the
# margin, 1 mm out of the boundary (Kinect wavehand, anchored, P 0.5: 1 point in 30 runs with 2 mm, 0 with 1 cm; the
# same executed error there and on 16 Bandai validation takes)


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
    compile_nearest()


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
        self.arms = np.zeros(len(limits.lower) - 2)  # the retargeter's last arm angles (set every tick)

    def executed(self, poses_raw: np.ndarray) -> np.ndarray:
        """The checked frames' joint targets (M, H', 12) of projections (M, H, 18), as the robot would run them."""
        m, h = poses_raw.shape[:2]
        q = retarget_batch(poses_raw.reshape(-1, 18), self.limits, self.arms, head=self.q_now[:2]).reshape(m, h, -1)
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
    """The last line on the executed command. The arm runs from where it is (the measured joints, which lag the
    targets: the servo's damping holds them about 0.1 s behind a fast target) towards this tick's target, so the
    path checked for each candidate target is the straight joint-space segment from the measured joints to it; a
    path is clear when it keeps the arms the margin from the body and the table, and their points the margin inside
    the boundary. This tick's target is the command when its path is clear. Otherwise (`guard_mode` "slide") each
    arm's step loses its part along the gradient of the limit it meets, as far as the linearized limit needs, and an
    arm whose step meets no limit keeps it; failing that, or in "cut", the candidates are points of the step from the
    last target to this tick's, both arms alike, the first clear one the command. From a configuration already
    nearer than the margin (a recording that starts with an arm against the body, a push, a lagging arm), a step is
    taken only if it gains clearance; otherwise the arms back out along the clearance's gradient. Every command stays
    within the joint limits and one velocity-limited step of the last."""

    def __init__(self, body: BodyModel, boundary: Box, cfg: SafetyConfig = SafetyConfig(),
                 limits: JointLimits | None = None, step_rad: float = 4.0 / 30.0) -> None:
        self.body, self.cfg = body, cfg
        self.boundary = boundary.shrunk(cfg.guard_box_margin_m)
        self._lo, self._hi = np.asarray(self.boundary.lower_m), np.asarray(self.boundary.upper_m)
        self.limits = limits or JointLimits.default()
        self.step_rad = step_rad
        self.shares = np.linspace(1.0, 0.0, cfg.guard_steps + 1)  # candidate targets: shares of the step
        self.along = np.linspace(0.0, 1.0, cfg.guard_steps + 1)[1:]  # points checked along each candidate's path
        self.cut = 0  # ticks on which the guard changed a step
        self.slid = 0  # ... of them, ticks on which the arms slid along their limits
        self.escapes = 0  # ... ticks on which it backed an arm out instead
        self.min_clearance_m = np.inf
        # which arm each pair's clearance belongs to (an arm-arm pair to both), and each arm's joints
        self._pair_arm = np.zeros((len(body.pairs), 2), dtype=bool)
        for k, (c, o) in enumerate(body.pairs):
            self._pair_arm[k, body.capsules[c].arm] = True
            if o < 0:
                self._pair_arm[k, body.capsules[-1 - o].arm] = True
        self._arm_joints = [np.arange(2, 7), np.arange(7, 12)]

    def slack(self, d: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Per configuration, how far [m] it is from the nearest of the guard's limits (negative: past it): the
        clearance to the body and the table beyond the margin, and the depth of its points inside the shrunk box."""
        return self.arm_slack(d, points).min(axis=1)

    def arm_slack(self, d: np.ndarray, points: np.ndarray) -> np.ndarray:
        """`slack` per arm (N, 2): its pairs' clearance beyond the margin (an arm-arm pair counts for both) and the
        depth of its points inside the shrunk box."""
        p = points.reshape(len(points), 2, -1, 3)
        depth = np.minimum(p - self._lo, self._hi - p).min(axis=(2, 3))  # (N, 2)
        body = np.where(self._pair_arm[None], (d - self.cfg.guard_margin_m)[:, :, None], np.inf).min(axis=1)
        return np.minimum(body, depth)

    def __call__(self, last: np.ndarray, target: np.ndarray, measured: np.ndarray | None = None
                 ) -> tuple[np.ndarray, bool]:
        """The guarded target and whether it was changed. `measured`: the joints now (None: at the last target).

        From a configuration clear by more than the step can sweep (`BodyModel.sweep_m`), the whole path is clear
        without checking it: one query instead of one per checked point."""
        start = last if measured is None else np.clip(measured, self.limits.lower, self.limits.upper)
        d0, p0 = self.body.evaluate(start[None])
        s0 = float(self.slack(d0, p0)[0])
        self.min_clearance_m = min(self.min_clearance_m, float(d0.min()))
        if s0 - self.body.sweep_m(target - start) >= 0.0:
            return target, False
        cands = last + self.shares[:, None] * (target - last)  # (C, 12)
        if self._clear(start, cands[:1], s0)[0]:  # the whole step first: most checked ticks end here
            return target, False
        self.cut += 1
        if self.cfg.guard_mode == "slide" and s0 >= 0.0:
            slid = self._slide(start, last, target, d0, p0)
            if slid is not None:
                self.slid += 1
                return slid, True
        ok = self._clear(start, cands[1:], s0)
        if ok.any():
            return cands[1 + int(np.argmax(ok))].copy(), True
        self.escapes += 1  # no share of the step is clear from here: back out, within one step of the last target
        return np.clip(self._escape(start, s0), last - self.step_rad, last + self.step_rad), True

    def _slide(self, start: np.ndarray, last: np.ndarray, target: np.ndarray, d0: np.ndarray, p0: np.ndarray,
               h: float = 0.02, rounds: int = 3) -> np.ndarray | None:
        """This tick's target with each arm's step, from `start` (clear), corrected along the gradient of its slack
        so that the linearized slack at the path's end is `SLIDE_BUFFER_M`; an arm predicted clear keeps its step.
        A path that is not clear is corrected again where it is worst, along the gradient there (the binding limit
        there may be another than at the start: a joint-space path bends the arm's points, and its middle may leave
        the box) less its parts along the limits corrected for before, so those stay met, `rounds` in all. The
        target whose path is clear, or None."""
        s_now = self.arm_slack(d0, p0)[0]
        grads = self._arm_gradients(np.repeat(start[None], 2, axis=0), s_now, h)
        q = target.copy()
        predicted = [s_now[a] + grads[a] @ (target[j] - start[j]) for a, j in enumerate(self._arm_joints)]
        share = np.ones(2)  # how much of a correction of the target moves the point the prediction is for
        met: list[list[np.ndarray]] = [[], []]  # per arm, the unit directions of the corrections made so far
        for k in range(rounds):
            for a, j in enumerate(self._arm_joints):
                g = grads[a]
                if predicted[a] >= SLIDE_BUFFER_M or float(g @ g) <= 1e-12:
                    continue
                # along the part of the gradient that leaves the limits met before as they are (two limits at
                # once: the hand at the box's side and the elbow at its top pull the roll opposite ways)
                free = g - sum((g @ b) * b for b in met[a])
                if float(free @ g) < 0.05 * float(g @ g):  # (nearly) a limit met before: along its gradient
                    free = g
                q[j] += (SLIDE_BUFFER_M - predicted[a]) / (share[a] * float(free @ g)) * free
                met[a].append(free / np.linalg.norm(free))
            q = np.clip(np.clip(q, last - self.step_rad, last + self.step_rad), self.limits.lower, self.limits.upper)
            paths = start + self.along[:, None] * (q - start)  # (S, 12)
            d, pts = self.body.evaluate(paths, exact=True)
            s = self.arm_slack(d, pts)  # (S, 2)
            if s.min() >= 0.0:
                return q
            if k == rounds - 1:
                break  # no round left to use another gradient
            worst = s.argmin(axis=0)
            grads = self._arm_gradients(paths[worst], s[worst, np.arange(2)], h)
            predicted = [float(s[worst[a], a]) if s[:, a].min() < 0.0 else SLIDE_BUFFER_M for a in range(2)]
            share = self.along[worst]
        return None

    def _arm_gradients(self, at: np.ndarray, base: np.ndarray, h: float) -> list[np.ndarray]:
        """Each arm's slack gradient over its own joints, arm a's at configuration at[a] whose slack is base[a]:
        forward differences of `h` rad, one MuJoCo query for both arms."""
        joints = np.concatenate(self._arm_joints)
        n = len(self._arm_joints[0])
        probes = np.repeat(at, n, axis=0)  # arm 0's probes around at[0], then arm 1's around at[1]
        probes[np.arange(len(joints)), joints] += h
        d, pts = self.body.evaluate(probes, exact=True)
        s = self.arm_slack(d, pts)
        return [(s[n * a : n * a + n, a] - base[a]) / h for a in range(2)]

    def _clear(self, start: np.ndarray, cands: np.ndarray, s0: float) -> np.ndarray:
        """Per candidate target (C, 12), whether its path from `start` (slack s0) is clear, or from a start already
        past the guard's limits, whether it gains slack (MuJoCo's distances, exact)."""
        paths = start + self.along[None, :, None] * (cands[:, None, :] - start)  # (C, S, 12)
        d, pts = self.body.evaluate(paths.reshape(-1, len(start)), exact=True)
        s = self.slack(d, pts).reshape(len(cands), len(self.along))
        return (s.min(axis=1) >= 0.0) if s0 >= 0.0 else (s[:, -1] > s0 + 1e-4)

    def clear_start(self, q: np.ndarray, max_steps: int = 60) -> np.ndarray:
        """A starting configuration clear of the body: q itself, or q backed out step by step (an offline run that
        begins in a recorded pose with an arm against the body; the live robot starts at home)."""
        q = np.asarray(q, dtype=np.float64).copy()
        for _ in range(max_steps):
            worst = float(self.body.evaluate(q[None], exact=True)[0].min())
            if worst >= self.cfg.guard_margin_m:
                break
            q = self._escape(q, worst - self.cfg.guard_margin_m, box=False)
        return q

    def _escape(self, q: np.ndarray, worst: float, h: float = 0.02, box: bool = True) -> np.ndarray:
        """One velocity-limited step of the arm joints up the gradient of the slack (with `box`) or of the body's
        clearance beyond the margin; `worst` is its value at q."""
        arm = np.arange(2, len(q))  # the neck stays where it is
        probes = np.repeat(q[None], len(arm), axis=0)
        probes[np.arange(len(arm)), arm] += h
        d, pts = self.body.evaluate(probes, exact=True)
        gained = (self.slack(d, pts) if box else d.min(axis=1) - self.cfg.guard_margin_m) - worst
        step = np.zeros_like(q)
        if np.max(np.abs(gained)) > 1e-9:
            step[arm] = self.step_rad * gained / np.max(np.abs(gained))
        return np.clip(q + step, self.limits.lower, self.limits.upper)
