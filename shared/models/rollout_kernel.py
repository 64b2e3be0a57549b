"""The decoder's batched rollout step, compiled (Numba): eq. (5)-(13) for M candidates after the gate GEMM, a
candidate at a time with no temporaries but one small scratch array. As whole-array numpy the same step is some twenty
calls over small arrays, which cost more than the GEMM itself; the loops keep a candidate's values in cache.

Every logistic is a tanh of half its argument (see `Decoder.__post_init__`), and tanh is `tanh32` below: a rational
function the compiler vectorizes (libm's scalar tanh would not be)."""

from __future__ import annotations

import numpy as np

from shared.compiled import compiled_vector

# tanh(x) ~ x P(x^2) / Q(x^2) on |x| <= 9 (beyond it tanh is 1 to float32's precision): a least-squares rational fit
# of degree (9, 8), refit with the error's weight (Sanathanan-Koerner iterations). Largest error on the range: 2e-8 in
# float64, 3.1e-7 as evaluated here in float32 (tests/shared/models/test_rollout_kernel.py holds it under 5e-7)
_P0, _P1, _P2, _P3, _P4 = (np.float32(9.99999906e-01), np.float32(1.33737389e-01), np.float32(3.48722949e-03),
                           np.float32(2.04827046e-05), np.float32(1.31997321e-08))
_Q1, _Q2, _Q3, _Q4 = (np.float32(4.67070358e-01), np.float32(2.58444301e-02), np.float32(3.27245358e-04),
                      np.float32(7.70891630e-07))
_LIMIT, _ONE, _HALF = np.float32(9.0), np.float32(1.0), np.float32(0.5)


@compiled_vector
def tanh32(x: np.float32) -> np.float32:
    """tanh of a float32, vectorizable (max error 5e-7); a NaN stays NaN (every clamp replaces only what exceeds)."""
    x = _LIMIT if x > _LIMIT else x
    x = -_LIMIT if x < -_LIMIT else x
    u = x * x
    r = x * ((((_P4 * u + _P3) * u + _P2) * u + _P1) * u + _P0) / ((((_Q4 * u + _Q3) * u + _Q2) * u + _Q1) * u + _ONE)
    r = _ONE if r > _ONE else r
    return -_ONE if r < -_ONE else r


@compiled_vector
def tanh32_array(x: np.ndarray) -> None:
    """`tanh32` in place over a float32 array of any shape (for tests and comparisons)."""
    flat = x.reshape(-1)
    for j in range(flat.shape[0]):
        flat[j] = tanh32(flat[j])


@compiled_vector
def rollout_step(t: np.ndarray, z_a: np.ndarray, z_b: np.ndarray, w: np.float32, s_half: np.ndarray, x: np.ndarray,
                 x_next: np.ndarray, w_out_t: np.ndarray, b_out_half: np.ndarray, in_scale: np.float32,
                 alpha_out: np.float32, residual: bool, mean: np.ndarray, std: np.ndarray, inv_std: np.ndarray,
                 out: np.ndarray, k: int, pre: np.ndarray) -> None:
    """One frame of the rollout for M candidates.

    t (M, 4H): [context | g] @ W / 2 for this frame, without the style; the style's half gate term is
    z_a + w z_b (z_a (1 or M, 4H), z_b (M, 4H)). t is overwritten with the four gates' tanh. s_half (M, H): s / 2,
    advanced in place. x (M, p*18 + H): this frame's input, the context poses, then g = 2 h / alpha_cell; the next
    frame's goes to x_next (a second buffer: the shifted context is a copy that does not overlap, and g is written
    where it will be read). w_out_t (18, H) and b_out_half (18,): eq. (10)'s layer with its halves folded in; mean,
    std, inv_std (18,): the pose standardization. The new standardized poses go to out[:, k] (M, horizon, 18);
    pre (M, 18) is scratch.

    The gates' tanh run in one loop over a whole row, and the output layer's in one loop over every candidate, so
    that they run in SIMD lanes: a tanh among other work in its loop, or one per limb between the output layer's dot
    products, waits out its own chain of dependent operations (the rollout's 20 frames were 0.2-0.3 ms slower so,
    4-5% of a rollout here)."""
    m, h4 = t.shape
    hd = h4 // 4
    n = w_out_t.shape[0]
    p18 = x.shape[1] - hd
    shared_a = z_a.shape[0] == 1
    for i in range(m):
        ti, zai, zbi, si, xi, xo = t[i], z_a[0 if shared_a else i], z_b[i], s_half[i], x[i], x_next[i]
        for j in range(h4):  # the gates' tanh of half their argument: input, input gate, forget gate, output gate
            ti[j] = tanh32(ti[j] + zai[j] + w * zbi[j])
        gi = xo[p18:]
        for j in range(hd):
            # eq. (6)-(8), halved: s/2 = a_in tanh(a/2) (1 + tanh(a_i/2)) / 4 + (1 + tanh(a_f/2)) / 2 * s/2
            s = si[j] * ((ti[2 * hd + j] + _ONE) * _HALF) + (ti[hd + j] + _ONE) * ti[j] * in_scale
            si[j] = s
            gi[j] = tanh32(s) * (ti[3 * hd + j] + _ONE)  # eq. (9): g = tanh(s/2) (1 + tanh(a_o/2)) = 2 h / a_cell
        for j in range(p18 - n):  # the context shifts by one pose
            xo[j] = xi[j + n]
        pi = pre[i]
        for o in range(0, n, 3):  # eq. (10)'s layer, a limb at a time: three dot products in one pass over g
            w0, w1, w2 = w_out_t[o], w_out_t[o + 1], w_out_t[o + 2]
            a0, a1, a2 = b_out_half[o], b_out_half[o + 1], b_out_half[o + 2]
            for j in range(hd):
                a0 += gi[j] * w0[j]
                a1 += gi[j] * w1[j]
                a2 += gi[j] * w2[j]
            pi[o], pi[o + 1], pi[o + 2] = a0, a1, a2
    flat = pre.reshape(-1)
    for j in range(flat.shape[0]):  # eq. (10): a_out tanh(./2), every candidate's at once
        flat[j] = tanh32(flat[j]) * alpha_out
    for i in range(m):  # then (11)-(12) and (27), a limb at a time
        xi, xo, pi = x[i], x_next[i], pre[i]
        for o in range(0, n, 3):
            v0, v1, v2 = pi[o], pi[o + 1], pi[o + 2]
            if residual:
                last, before = p18 - n + o, p18 - 2 * n + o
                v0 += np.float32(2.0) * xi[last] - xi[before]
                v1 += np.float32(2.0) * xi[last + 1] - xi[before + 1]
                v2 += np.float32(2.0) * xi[last + 2] - xi[before + 2]
            v0, v1, v2 = v0 * std[o] + mean[o], v1 * std[o + 1] + mean[o + 1], v2 * std[o + 2] + mean[o + 2]
            r = _ONE / max(np.sqrt(v0 * v0 + v1 * v1 + v2 * v2), np.float32(1e-9))  # back on the unit sphere
            v0, v1, v2 = (v0 * r - mean[o]) * inv_std[o], (v1 * r - mean[o + 1]) * inv_std[o + 1], \
                (v2 * r - mean[o + 2]) * inv_std[o + 2]
            xo[p18 - n + o], xo[p18 - n + o + 1], xo[p18 - n + o + 2] = v0, v1, v2
            out[i, k, o], out[i, k, o + 1], out[i, k, o + 2] = v0, v1, v2


def compile_rollout() -> None:
    """Run the step once on a small input with the types a rollout passes: the first run on a machine compiles it
    (about 5 s, cached beside the source)."""
    f32 = np.float32
    m, hd, n, p = 2, 4, 18, 5
    t, z = np.zeros((m, 4 * hd), f32), np.zeros((m, 4 * hd), f32)
    x, out = np.zeros((m, p * n + hd), f32), np.zeros((m, 1, n), f32)
    ones = np.ones(n, f32)
    rollout_step(t, z[:1], z, f32(0.0), np.zeros((m, hd), f32), x, x.copy(), np.zeros((n, hd), f32),
                 np.zeros(n, f32), f32(0.25), f32(4.0), False, ones * 0, ones, ones, out, 0, np.zeros((m, n), f32))
