"""The evolutionary collision search (§3.3.2, eq. 14-16): tune the style so the projected motion stays inside the
boundary while staying close to what the original style would do. Bounded in time; deterministic given a seed."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shared.boundary import Box
from shared.features import DEFAULT_GEOMETRY, ArmGeometry, arm_points
from shared.models.decoder import Decoder, DecoderState


@dataclass(frozen=True)
class SearchConfig:
    """Population, operators, stopping rule and budget of the search."""

    horizon_frames: int = 20  # H: frames projected ahead
    population: int = 64  # M: candidates per generation (one batched rollout)
    elite: int = 8  # winners kept as the next generation's sample
    mutation_sigma: float = 0.6  # sigma of eq. (14), in standardized style units
    crossover_frac: float = 0.35  # share of a generation made by mask crossover, eq. (15)
    gamma: float = 0.5  # stop once some F_i < gamma (one collision point costs 1, so F < 0.5 means none)
    max_iterations: int = 12
    budget_ms: float | None = 25.0  # hard wall-clock budget per replan; None: the iteration cap alone
    margin_m: float = 0.02  # the search aims this far inside the boundary, so decoding noise stays inside
    collision_weight: float = 1.0  # cost per (point, axis, frame) outside, eq. (32)
    previous_winners: int = 4  # the last winners seeded into the first generation (z'_{t-1..t-p})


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
    pts = arm_points(poses_raw, geometry)[..., 1:, :]  # (M, H, arm, 3, xyz): elbows, wrists, hand tips
    lo, hi = np.asarray(box.lower_m), np.asarray(box.upper_m)
    return np.count_nonzero((pts >= hi) | (pts <= lo), axis=(1, 2, 3, 4))


class CollisionSearch:
    """Evolve styles with the decoder as the simulator."""

    def __init__(self, decoder: Decoder, boundary: Box, geometry: ArmGeometry = DEFAULT_GEOMETRY,
                 cfg: SearchConfig = SearchConfig(), clock: Callable[[], float] = time.perf_counter) -> None:
        self.dec = decoder
        self.boundary = boundary
        m = cfg.margin_m
        self.inner = Box(tuple(v + m for v in boundary.lower_m), tuple(v - m for v in boundary.upper_m))  # type: ignore[arg-type]
        self.geometry = geometry
        self.cfg = cfg
        self.clock = clock

    def project(self, state: DecoderState, styles: np.ndarray) -> np.ndarray:
        """Raw limb vectors (M, H, 18) of each style's projection from a copy of the state."""
        return self.dec.pose_std.invert(self.dec.rollout(state, styles, self.cfg.horizon_frames))

    def collisions(self, state: DecoderState, style: np.ndarray) -> int:
        """Projected collision points of one style against the boundary itself."""
        return int(count_outside(self.project(state, style[None]), self.boundary, self.geometry)[0])

    def search(self, state: DecoderState, style: np.ndarray, winners: list[np.ndarray], rng: np.random.Generator
               ) -> SearchResult:
        """Find a style whose projection stays inside, close to the original's (eq. 16)."""
        cfg = self.cfg
        t0 = self.clock()
        original = self.project(state, style[None])  # (1, H, 18)
        orig_std = self.dec.pose_std.apply(original)
        original_collisions = int(count_outside(original, self.boundary, self.geometry)[0])
        sample = np.stack([style, *winners[-cfg.previous_winners :]])  # Z^(x)_1
        best_z, best_f, best_s, best_c = style, np.inf, 0.0, original_collisions
        evaluations, iterations, converged = 0, 0, False
        while iterations < cfg.max_iterations:
            cands = self._offspring(sample, rng)
            if iterations == 0:
                cands[: len(sample)] = sample  # the originals compete as they are
            poses = self.project(state, cands)
            sim = np.mean((self.dec.pose_std.apply(poses) - orig_std) ** 2, axis=(1, 2))  # S of eq. (16)
            col = count_outside(poses, self.inner, self.geometry)  # C of eq. (16), with the margin
            fit = sim + cfg.collision_weight * col
            evaluations += len(cands)
            iterations += 1
            order = np.argsort(fit, kind="stable")
            if fit[order[0]] < best_f:
                k = order[0]
                best_z, best_f, best_s = cands[k], float(fit[k]), float(sim[k])
                best_c = int(count_outside(poses[k : k + 1], self.boundary, self.geometry)[0])
            sample = cands[order[: cfg.elite]]
            if best_f < cfg.gamma:
                converged = True
                break
            if cfg.budget_ms is not None:
                elapsed_ms = (self.clock() - t0) * 1e3
                # stop when another generation (about as long as the average one so far) would overrun the budget
                if elapsed_ms * (iterations + 1) / iterations >= cfg.budget_ms:
                    break
        return SearchResult(best_z.copy(), best_f, best_s, best_c, original_collisions, iterations, evaluations,
                            (self.clock() - t0) * 1e3, converged)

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
