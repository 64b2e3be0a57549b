"""The evolutionary collision search (§3.3.2, eq. 14-16): tune the style so the projected motion stays inside the
boundary while staying close to what the original style would do. Bounded in time; deterministic given a seed."""

from __future__ import annotations

import functools
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize

from shared.boundary import Box
from shared.errors import ConfigError, require_positive
from shared.features import DEFAULT_GEOMETRY, ArmGeometry, arm_points
from shared.models.decoder import Decoder, DecoderState
from shared.nearest_kernel import solve_on_walls

_ON_WALL_M = 1e-6  # a point this near a wall of the box rests on it (the last answer's walls)
_INSIDE_M = 1e-7  # the Newton solve's answer rests this far inside its walls: the box's tests are strict, and an
# answer exactly on a wall would be outside by rounding


@dataclass(frozen=True)
class SearchConfig:
    """Population, operators, stopping rule and budget of the search."""

    horizon_frames: int = 20  # H: frames projected ahead
    population: int = 32  # M: candidates per generation (one batched rollout)
    elite: int = 6  # winners kept as the next generation's sample
    mutation_sigma: float = 0.6  # sigma of eq. (14), in standardized style units
    crossover_frac: float = 0.35  # share of a generation made by mask crossover, eq. (15)
    gamma: float = 0.5  # stop once some F_i < gamma (one collision point costs 1, so F < 0.5 means none)
    max_iterations: int = 12  # generations per replan at most (the budget may stop it sooner)
    budget_ms: float | None = 25.0  # wall-clock budget per replan (the p99 of its time); None: the iteration cap alone
    # A live robot's replan runs in what is left of its tick's period (`within`): at most 3/4 of it (25 ms at 30 Hz)
    limit_ms: float = 30.0  # hard wall-clock limit per replan, kept through a stall of --search.stall-ms
    # ... at most 9/10 of the tick's period (30 ms at 30 Hz)
    stall_ms: float = 7.0  # the pause a generation may suffer when the machine takes the core away
    # (a 2-core VM: +4-6.5 ms of steal time, about once in 1500 generations of 3 ms)
    margin_m: float = 0.02  # the search aims this far inside the boundary, so decoding noise stays inside
    collision_weight: float = 1.0  # cost per (point, axis, frame) outside, eq. (32)
    previous_winners: int = 4  # the last winners seeded into the first generation (z'_{t-1..t-p})

    def __post_init__(self) -> None:
        if self.horizon_frames < 1 or self.max_iterations < 1 or self.previous_winners < 0:
            raise ConfigError("--search.horizon-frames and --search.max-iterations must be at least 1, "
                              "--search.previous-winners at least 0")
        if not 1 <= self.elite <= self.population:
            raise ConfigError(f"--search.elite must lie in [1, --search.population = {self.population}], "
                              f"got {self.elite}")
        if not (self.mutation_sigma > 0 and 0 <= self.crossover_frac <= 1 and self.margin_m >= 0):
            raise ConfigError("--search.mutation-sigma must be positive, --search.crossover-frac in [0, 1] and "
                              "--search.margin-m at least 0")
        require_positive("--search.budget-ms", self.budget_ms, "stop on --search.max-iterations alone")
        if self.budget_ms is not None and not (self.limit_ms >= self.budget_ms and self.stall_ms >= 0):
            raise ConfigError(f"--search.limit-ms must be at least --search.budget-ms = {self.budget_ms} and "
                              f"--search.stall-ms at least 0, got {self.limit_ms} and {self.stall_ms}")


    def within(self, period_ms: float) -> SearchConfig:
        """This config with its budget and hard limit cut to fit a tick of `period_ms`, so a replan (which runs
        once the tick's command is out) ends before the next tick is due: at most `BUDGET_SHARE` and `LIMIT_SHARE`
        of the period (the same as these at 30 Hz; at 60 Hz a 25 ms replan made every replan's next tick late)."""
        if self.budget_ms is None:
            return self
        limit = min(self.limit_ms, LIMIT_SHARE * period_ms)
        return replace(self, budget_ms=min(self.budget_ms, BUDGET_SHARE * period_ms, limit), limit_ms=limit)


BUDGET_SHARE = 0.75  # of a tick's period, a replan's budget at most (`SearchConfig.within`)
LIMIT_SHARE = 0.9  # ... and its hard limit


@dataclass(frozen=True)
class SearchResult:
    """The best style found, its cost, and what the search spent."""

    style: np.ndarray
    fitness: float
    similarity: float
    collisions: int  # projected collision points of the best style (against the un-shrunk boundary)
    original_collisions: int
    iterations: int
    evaluations: int
    elapsed_ms: float
    converged: bool


def count_outside(poses_raw: np.ndarray, box: Box, geometry: ArmGeometry) -> np.ndarray:
    """Collision points (eq. 32) of each candidate's projection: raw limb vectors (M, H, 18) -> (M,)."""
    return _outside(_box_points(poses_raw, geometry), box)


def nearest_inside(arm_raw: np.ndarray, arm: int, box: Box, geometry: ArmGeometry, weights: np.ndarray,
                   margin_m: float, start: np.ndarray | None = None, tol: float = 1e-5,
                   newton: bool = True) -> np.ndarray | None:
    """The arm's pose nearest `arm_raw` (its three raw unit limb vectors, (9,)) in the weighted distance
    sum(weights * (x - arm_raw)**2) whose elbow, wrist and hand tip lie `margin_m` inside the box; None when the
    solver fails. The points are linear in the limb vectors, so the box is 18 linear constraints; the unit lengths
    are 3 equalities. `start` warm-starts it (the last tick's answer keeps it on one branch).

    With `newton`, first the walls `start` rests on (cold: those `arm_raw` crosses) are held as equalities and the
    KKT equations solved by Newton's method, walls added or let go as the answer asks (`solve_on_walls`, compiled:
    50-100 us); its answer is taken when it is a strict local minimum of the whole problem. Otherwise, or without
    `newton`, SLSQP (0.3-3 ms), to `tol` in the distance (1e-5 moves the answer by about 1e-3). A cold start that
    fails (a limb along a wall's normal: a T-pose, an arm straight up) is solved again from five starts off it, and
    the nearest answer taken (6 ms a time at the median, 18 at the p99)."""
    v = np.asarray(arm_raw, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        return None
    a_ineq, b_ineq = _arm_walls(arm, box, geometry, float(margin_m))
    w = np.asarray(weights, dtype=np.float64)
    x0 = v if start is None else np.asarray(start, dtype=np.float64)
    if newton:
        walls = [a_ineq @ x0 + b_ineq < _ON_WALL_M] if start is not None else []
        walls.append(a_ineq @ v + b_ineq < 0.0)
        for i, active in enumerate(walls):
            if i and np.array_equal(active, walls[0]):
                continue
            try:
                x, ok = solve_on_walls(v, w, a_ineq, b_ineq - _INSIDE_M, x0, active)
            except np.linalg.LinAlgError:  # a singular step the determinant's guard let through: SLSQP decides
                ok = False
            if ok:
                return x

    def unit(x: np.ndarray) -> np.ndarray:
        return np.sum(x.reshape(3, 3) ** 2, axis=1) - 1.0

    def unit_jac(x: np.ndarray) -> np.ndarray:
        u = x.reshape(3, 3)
        j = np.zeros((3, 9))
        for i in range(3):
            j[i, 3 * i: 3 * i + 3] = 2.0 * u[i]
        return j

    r = minimize(lambda x: float(np.sum(w * (x - v) ** 2)), x0, jac=lambda x: 2.0 * w * (x - v), method="SLSQP",
                 constraints=[{"type": "ineq", "fun": lambda x: a_ineq @ x + b_ineq, "jac": lambda x: a_ineq},
                              {"type": "eq", "fun": unit, "jac": unit_jac}],
                 options={"maxiter": 50, "ftol": tol})
    x = r.x.reshape(3, 3)
    x = (x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-9)).ravel()
    if not r.success or np.any(a_ineq @ x + b_ineq < -1e-3):
        if start is None:  # a limb along a wall's normal (a T-pose, an arm straight up or ahead) gives the solver
            # no direction to leave the wall by (the unit length's tangent is normal to it): the nearest of the
            # answers from starts just off it, and from one inside
            answers = [nearest_inside(v, arm, box, geometry, w, margin_m, start=s, tol=tol, newton=newton)
                       for s in (*_off_axis_starts(v), _INSIDE_START)]
            found = [a for a in answers if a is not None]
            return min(found, key=lambda a: float(np.sum(w * (a - v) ** 2))) if found else None
        return None
    return x


_INSIDE_START = np.array([0.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0])  # the elbow down, the forearm and hand
# ahead: inside the robot's box with its margin, and off every wall's normal
_OFF_AXIS = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0]]) / np.sqrt(3.0)


def _off_axis_starts(v: np.ndarray, step: float = 0.2) -> list[np.ndarray]:
    """`v` (9,) with every limb tilted by `step` towards each of four directions that lie along no axis."""
    out = []
    for d in _OFF_AXIS:
        x = v.reshape(3, 3) + step * d
        out.append((x / np.linalg.norm(x, axis=1, keepdims=True)).ravel())
    return out


@functools.lru_cache(maxsize=64)
def _arm_walls(arm: int, box: Box, geometry: ArmGeometry, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The box's walls as 18 rows on an arm's limb vectors: a @ x + b >= 0 keeps its elbow, wrist and hand tip
    `margin_m` inside (the points are linear in the vectors: the shoulder plus the lengths' cumulative sums)."""
    lengths = np.asarray(geometry.lengths_m[3 * arm: 3 * arm + 3])
    shoulder = np.array([(arm - 0.5) * geometry.shoulder_width_m, 0.0, 0.0])
    to_points = np.kron(np.tril(np.ones((3, 3))) * lengths[None, :], np.eye(3))  # (9 point coords, 9 vector coords)
    lo = np.tile(np.asarray(box.lower_m) + margin_m - shoulder, 3)
    hi = np.tile(np.asarray(box.upper_m) - margin_m - shoulder, 3)
    return np.vstack([to_points, -to_points]), np.concatenate([-lo, hi])  # cached: shared, never written to


def _box_points(poses_raw: np.ndarray, geometry: ArmGeometry) -> np.ndarray:
    """The points eq. (32) checks: elbows, wrists and hand tips (M, H, arm, 3, xyz) of raw limb vectors (M, H, 18)."""
    return arm_points(poses_raw, geometry)[..., 1:, :]


def _outside(pts: np.ndarray, box: Box) -> np.ndarray:
    """(point, axis, frame) values of each candidate's points (M, H, arm, 3, xyz) outside the box: (M,)."""
    lo, hi = np.asarray(box.lower_m), np.asarray(box.upper_m)
    return np.count_nonzero((pts >= hi) | (pts <= lo), axis=(1, 2, 3, 4))


class Constraint(ABC):
    """What the search keeps a projected motion clear of: candidates' raw limb vectors (M, H, 18) in, scores out."""

    @abstractmethod
    def cost(self, poses_raw: np.ndarray) -> np.ndarray:
        """The collision term C of eq. (16) per candidate (M,), with the search's margin: 0 means clear."""

    @abstractmethod
    def count(self, poses_raw: np.ndarray) -> np.ndarray:
        """Violations per candidate (M,) without the margin: what is reported as its collisions."""

    def scores(self, poses_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`cost` and `count` at once (a constraint that shares their work overrides this)."""
        return self.cost(poses_raw), self.count(poses_raw)


class PointBox(Constraint):
    """The paper's constraint: elbow, wrist and hand-tip points of the decoded limb vectors inside a box (eq. 32)."""

    def __init__(self, boundary: Box, geometry: ArmGeometry = DEFAULT_GEOMETRY, margin_m: float = 0.02,
                 weight: float = 1.0) -> None:
        self.boundary, self.geometry, self.weight = boundary, geometry, weight
        self.inner = boundary.shrunk(margin_m)

    def cost(self, poses_raw: np.ndarray) -> np.ndarray:
        """One per (point, axis, frame) outside the shrunk box."""
        return self.weight * count_outside(poses_raw, self.inner, self.geometry).astype(np.float64)

    def count(self, poses_raw: np.ndarray) -> np.ndarray:
        """(point, axis, frame) values outside the box itself."""
        return count_outside(poses_raw, self.boundary, self.geometry)

    def scores(self, poses_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`cost` and `count` from one rebuild of the points."""
        pts = _box_points(poses_raw, self.geometry)
        return self.weight * _outside(pts, self.inner).astype(np.float64), _outside(pts, self.boundary)


class CollisionSearch:
    """Evolve styles with the decoder as the simulator, against a constraint (by default the paper's box)."""

    def __init__(self, decoder: Decoder, boundary: Box, geometry: ArmGeometry = DEFAULT_GEOMETRY,
                 cfg: SearchConfig = SearchConfig(), clock: Callable[[], float] = time.perf_counter,
                 constraint: Constraint | None = None) -> None:
        self.dec = decoder
        self.boundary = boundary
        self.geometry = geometry
        self.cfg = cfg
        self.clock = clock
        self.generation_ms: deque[float] = deque(maxlen=200)  # the recent generations' wall times, across replans
        self.constraint = constraint or PointBox(boundary, geometry, cfg.margin_m, cfg.collision_weight)

    def project(self, state: DecoderState, styles: np.ndarray, glide: tuple[np.ndarray, float] | None = None
                ) -> np.ndarray:
        """Raw limb vectors (M, H, 18) of each style's projection from a copy of the state; `glide` as in
        `Decoder.rollout` (the styles are approached from the decoder's current style, as the robot does)."""
        return self.dec.pose_std.invert(self.dec.rollout(state, styles, self.cfg.horizon_frames, glide))

    def collisions(self, state: DecoderState, style: np.ndarray, glide: tuple[np.ndarray, float] | None = None
                   ) -> int:
        """Projected collisions of one style, without the margin."""
        return int(self.constraint.count(self.project(state, style[None], glide))[0])

    def search(self, state: DecoderState, style: np.ndarray, winners: list[np.ndarray], rng: np.random.Generator,
               glide: tuple[np.ndarray, float] | None = None) -> SearchResult:
        """Find a style whose projection stays inside, close to the original's (eq. 16)."""
        cfg = self.cfg
        t0 = self.clock()
        sample = np.stack([style, *winners[-cfg.previous_winners :]])  # Z^(x)_1
        best_z, best_f, best_s, best_c = style, np.inf, 0.0, 0
        evaluations, iterations, converged = 0, 0, False
        longest_ms = 0.0  # the longest generation so far
        orig_std, original_collisions = None, 0
        while iterations < cfg.max_iterations:
            gen_start = self.clock()
            cands = self._offspring(sample, rng)
            if iterations == 0:
                cands[: len(sample)] = sample  # the originals compete as they are: the first is the style itself
            poses = self.project(state, cands, glide)
            poses_std = self.dec.pose_std.apply(poses)
            cost, count = self.constraint.scores(poses)
            if orig_std is None:  # the original's projection is the first generation's first candidate
                orig_std, original_collisions = poses_std[:1], int(count[0])
            sim = np.mean((poses_std - orig_std) ** 2, axis=(1, 2))  # S of eq. (16)
            fit = sim + cost  # S + C of eq. (16), C with the margin
            evaluations += len(cands)
            iterations += 1
            order = np.argsort(fit, kind="stable")
            if fit[order[0]] < best_f:
                k = order[0]
                best_z, best_f, best_s = cands[k], float(fit[k]), float(sim[k])
                best_c = int(count[k])
            sample = cands[order[: cfg.elite]]
            if best_f < cfg.gamma:
                converged = True
                break
            if cfg.budget_ms is not None:
                now = self.clock()
                self.generation_ms.append((now - gen_start) * 1e3)
                longest_ms = max(longest_ms, self.generation_ms[-1])
                # stop when another generation a quarter longer than the longest of this replan, or than the 90th
                # percentile of the recent ones (the machine's speed drifts), would overrun the budget, or when one
                # stalled by the machine would overrun the hard limit
                next_ms, spent_ms = max(longest_ms, self._slow_generation_ms()), (now - t0) * 1e3
                if spent_ms + 1.25 * next_ms >= cfg.budget_ms or spent_ms + next_ms + cfg.stall_ms >= cfg.limit_ms:
                    break
        return SearchResult(best_z.copy(), best_f, best_s, best_c, original_collisions, iterations, evaluations,
                            (self.clock() - t0) * 1e3, converged)

    def _slow_generation_ms(self) -> float:
        """The 90th percentile of the recent generations' times (0 until there are ten)."""
        return float(np.percentile(self.generation_ms, 90)) if len(self.generation_ms) >= 10 else 0.0

    def _offspring(self, sample: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A generation from the sample: Gaussian mutation (eq. 14) and mask crossover (eq. 15)."""
        cfg = self.cfg
        m = cfg.population
        n_cross = round(cfg.crossover_frac * m) if len(sample) > 1 else 0
        parents = sample[rng.integers(0, len(sample), m - n_cross)]
        mutated = parents + rng.normal(0.0, cfg.mutation_sigma, parents.shape)
        a = sample[rng.integers(0, len(sample), n_cross)]
        b = sample[rng.integers(0, len(sample), n_cross)]
        mask = rng.random(a.shape) < 0.5
        return np.concatenate([mutated, np.where(mask, a, b)])
