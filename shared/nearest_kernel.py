"""The nearest safe arm pose, solved for a known set of active walls (compiled, Numba).

`shared.search.nearest_inside` asks for the arm pose nearest a target (a weighted distance over its three unit limb
vectors) whose points lie inside a box: 18 linear inequalities on the points and 3 unit lengths. SLSQP solves it in
0.7-3.6 ms, most of it Python's overhead around 9 unknowns. From one tick to the next the answer usually rests on
the same walls, and then the optimum is the root of the KKT equations with those walls as equalities: Newton's
method on them converges in a few steps from the last answer. `solve_on_walls` does that and checks every
condition of a local minimum (the other walls satisfied, the walls' multipliers non-negative, the Hessian positive
on the constraints' tangent space); the caller falls back to SLSQP when any fails, so the answer is always one
SLSQP would accept."""

from __future__ import annotations

import numpy as np

from shared.compiled import compiled

_MAX_NEWTON = 20
_STEP_TOL = 1e-12  # |dx|_inf at which Newton has converged
_FEASIBLE_TOL = 1e-9  # a wall counts as satisfied this far outside (metres)
_MULTIPLIER_TOL = -1e-9  # an active wall's multiplier may not be below this
_CURVATURE_TOL = 1e-9  # the reduced Hessian's smallest eigenvalue must exceed this
_MAX_CHANGES = 6  # walls added or let go before the caller's SLSQP takes over


@compiled
def _jacobian(x: np.ndarray, a: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The equalities' Jacobian at x: the three unit lengths' gradients, then the walls `rows`: (3 + len(rows), 9)."""
    jac = np.zeros((3 + rows.shape[0], 9))
    for k in range(3):
        for j in range(3):
            jac[k, 3 * k + j] = 2.0 * x[3 * k + j]
    for i in range(rows.shape[0]):
        jac[3 + i] = a[rows[i]]
    return jac


@compiled
def _newton(v: np.ndarray, w: np.ndarray, a: np.ndarray, b: np.ndarray, x0: np.ndarray,
            rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Newton's method on the KKT equations with the unit lengths and the walls `rows` as equalities, from `x0`:
    (x, multipliers (3 + len(rows)), converged)."""
    n = 9
    m = 3 + rows.shape[0]
    x = x0.copy()
    jac = _jacobian(x, a, rows)
    # first multipliers: least squares of the stationarity condition grad f = J^T y at x0
    y = np.linalg.lstsq(jac.T, 2.0 * w * (x - v))[0]
    kkt = np.zeros((n + m, n + m))
    rhs = np.zeros(n + m)
    for _ in range(_MAX_NEWTON):
        jac = _jacobian(x, a, rows)
        kkt[:, :] = 0.0
        for i in range(n):
            kkt[i, i] = 2.0 * w[i] - 2.0 * y[i // 3]  # the Lagrangian's Hessian: the unit lengths' curvature
        kkt[:n, n:] = -jac.T
        kkt[n:, :n] = jac
        rhs[:n] = -2.0 * w * (x - v)
        for k in range(3):
            rhs[n + k] = -(x[3 * k] ** 2 + x[3 * k + 1] ** 2 + x[3 * k + 2] ** 2 - 1.0)
        for i in range(rows.shape[0]):
            rhs[n + 3 + i] = -(a[rows[i]] @ x + b[rows[i]])
        if not np.all(np.isfinite(kkt)) or abs(np.linalg.det(kkt)) < 1e-200:
            return x, y, False
        sol = np.linalg.solve(kkt, rhs)
        x = x + sol[:n]
        y = sol[n:]
        if not np.all(np.isfinite(x)):
            return x, y, False
        if np.max(np.abs(sol[:n])) < _STEP_TOL:
            return x, y, True
    return x, y, False


@compiled
def solve_on_walls(v: np.ndarray, w: np.ndarray, a: np.ndarray, b: np.ndarray, x0: np.ndarray,
                   active: np.ndarray) -> tuple[np.ndarray, bool]:
    """Minimize sum(w * (x - v)**2) subject to |x[3k:3k+3]| = 1 (k = 0, 1, 2) and a @ x + b >= 0, starting with
    the rows `active` (bool (18,)) held as equalities: Newton's method on the KKT equations from `x0` (9,), then a
    wall the answer crosses is added (the farthest crossed) or a wall that pulls instead of pushes is let go (the
    most negative multiplier), a few times at most.

    Returns (x, ok): ok when x is a strict local minimum of the whole problem (every row of a @ x + b >= -1e-9,
    the walls' multipliers >= 0, the Lagrangian's Hessian positive definite on the tangent space of the walls and
    the unit lengths)."""
    n = 9
    on = active.copy()
    x = x0.copy()
    for _ in range(_MAX_CHANGES):
        rows = np.flatnonzero(on)
        if 3 + rows.shape[0] > n:
            return x, False
        x, y, converged = _newton(v, w, a, b, x, rows)
        if not converged:
            return x, False
        slack = a @ x + b
        worst = -1
        for i in range(slack.shape[0]):
            if not on[i] and slack[i] < -_FEASIBLE_TOL and (worst < 0 or slack[i] < slack[worst]):
                worst = i
        if worst >= 0:
            on[worst] = True
            continue
        weakest = -1
        for i in range(rows.shape[0]):
            if y[3 + i] < _MULTIPLIER_TOL and (weakest < 0 or y[3 + i] < y[3 + weakest]):
                weakest = i
        if weakest >= 0:
            on[rows[weakest]] = False
            continue
        return x, _curved_up(x, y, w, a, rows)
    return x, False


@compiled
def _curved_up(x: np.ndarray, y: np.ndarray, w: np.ndarray, a: np.ndarray, rows: np.ndarray) -> bool:
    """The second-order condition of a strict local minimum: the Lagrangian's Hessian positive definite on the
    tangent space of the equalities (their Jacobian of full rank)."""
    n = 9
    m = 3 + rows.shape[0]
    jac = _jacobian(x, a, rows)
    hess = np.zeros((n, n))
    for i in range(n):
        hess[i, i] = 2.0 * w[i] - 2.0 * y[i // 3]
    _, s, vt = np.linalg.svd(jac)
    rank = 0
    for i in range(s.shape[0]):
        if s[i] > 1e-10 * s[0]:
            rank += 1
    if rank < m:
        return False  # dependent walls: left to SLSQP
    z = vt[rank:].T.copy()
    return z.shape[1] == 0 or np.min(np.linalg.eigvalsh(z.T @ hess @ z)) > _CURVATURE_TOL


def compile_nearest() -> None:
    """Run the solver once with the types `nearest_inside` passes: the first run on a machine compiles it."""
    a = np.vstack([np.eye(9), -np.eye(9)])
    solve_on_walls(np.zeros(9), np.ones(9), a, np.full(18, 2.0), np.tile([1.0, 0.0, 0.0], 3), np.zeros(18, np.bool_))
