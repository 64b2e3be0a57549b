import numpy as np

from shared.boundary import Box
from shared.features import renormalize
from shared.policies import POLICIES, ConstantVelocityKalman, HoldLastPose, LinearExtrapolation, ReactiveClamp


def _stream(n=60):
    t = np.arange(n) / 30
    x = np.tile([0.0, -1.0, 0.0], 6)[None].repeat(n, 0)
    x[:, 12] = 0.5 * np.sin(2 * np.pi * t)
    return renormalize(x)


def test_hold_repeats_last_received():
    x = _stream()
    got = HoldLastPose(x[0]).run(x, np.array([True, False, False] * 20))
    np.testing.assert_array_equal(got[1], x[0])
    np.testing.assert_array_equal(got[3], x[3])


def test_extrapolation_continues_velocity_and_kalman_tracks():
    x = _stream()
    mask = np.ones(60, dtype=bool)
    mask[20:23] = False
    ext = LinearExtrapolation(x[0]).run(x, mask)
    hold = HoldLastPose(x[0]).run(x, mask)
    assert np.abs(ext[20:23] - x[20:23]).mean() < np.abs(hold[20:23] - x[20:23]).mean()
    kal = ConstantVelocityKalman(x[0]).run(x, np.ones(60, dtype=bool))
    assert np.abs(kal[10:] - x[10:]).max() < 0.05
    assert set(POLICIES) == {"hold", "extrapolate", "kalman"}
    for out in (ext, kal):
        np.testing.assert_allclose(np.linalg.norm(out.reshape(-1, 6, 3), axis=-1), 1.0, atol=1e-9)


def test_reactive_clamp_holds_the_arm_that_leaves():
    down = np.tile([0.0, -1.0, 0.0], 6)
    box = Box((-1, -0.55, -1), (1, 1, 1))  # the hanging hand tips (y = -0.60) are outside
    inside = np.tile([0.0, -0.7071, 0.7071], 6)
    clamp = ReactiveClamp(box, renormalize(inside))
    out, clamped = clamp(down)
    assert clamped and np.allclose(out, renormalize(inside))
    half = renormalize(inside).copy()
    half[9:] = down[9:]
    out, clamped = clamp(half)
    assert clamped and np.allclose(out[:9], half[:9]) and np.allclose(out[9:], renormalize(inside)[9:])
