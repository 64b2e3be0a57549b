import numpy as np
import pytest

from shared.boundary import DEFAULT_BOUNDARY, Box, boundary_from_dict
from shared.errors import ConfigError
from shared.features import ArmGeometry, arm_points
from shared.metrics import (
    RunningJerk,
    Window,
    collision_points,
    dtw_align,
    jerk_index,
    ldlj,
    mse,
    mse_dtw,
    smoothness,
    sparc,
)


def test_jerk_of_a_cubic_is_its_constant_third_difference():
    t = np.arange(50, dtype=float)
    y = np.stack([2.0 * t**3, -t**3 + 4 * t], axis=-1)
    # third difference of a t^3 is 6 a per frame (no division by dt)
    assert jerk_index(y) == pytest.approx((12.0 + 6.0) / 2)
    assert jerk_index(np.stack([t, t**2], axis=-1)) == pytest.approx(0.0)


def test_sparc_and_ldlj_of_a_gaussian_speed_profile():
    fps = 200.0
    t = np.arange(-3.0, 3.0, 1 / fps)  # +- 3 sigma
    v = np.exp(-0.5 * t**2)
    assert sparc(v, fps) == pytest.approx(-1.41, abs=0.02)
    assert ldlj(v, fps) == pytest.approx(-5.8, abs=0.2)
    # a jerkier profile scores lower on both
    bumpy = v * (1 + 0.2 * np.sin(2 * np.pi * 3 * t))
    assert sparc(bumpy, fps) < sparc(v, fps) and ldlj(bumpy, fps) < ldlj(v, fps)


def test_mse_and_dtw_aligned_mse():
    t = np.linspace(0, 4 * np.pi, 120)
    truth = np.stack([np.sin(t), np.cos(t)], axis=-1)
    shifted = np.stack([np.sin(t - 0.4), np.cos(t - 0.4)], axis=-1)
    assert mse(shifted, truth) > 0.05
    assert mse_dtw(shifted, truth, band_frames=25) < 0.05 * mse(shifted, truth)
    assert mse_dtw(truth, truth) == pytest.approx(0.0)
    assert dtw_align(shifted, truth).shape == truth.shape
    # the band limits the warp: a tight band cannot undo a large shift
    assert mse_dtw(shifted, truth, band_frames=1) > mse_dtw(shifted, truth, band_frames=25)


def test_mse_dtw_single_feature_and_unequal_lengths():
    x = np.sin(np.linspace(0, 6, 80))[:, None]
    y = np.sin(np.linspace(0, 6, 100))[:, None]
    assert mse_dtw(x, y) < 0.01


def test_collision_points_count_per_point_axis_frame():
    geom = ArmGeometry()
    down = np.tile([0.0, -1.0, 0.0], 6)[None, :]  # arms hanging straight down
    pts = arm_points(down, geom)
    lowest = pts[0, :, 3, 1].min()  # hand tips
    box = Box((-1.0, lowest + 0.01, -1.0), (1.0, 1.0, 1.0))
    assert collision_points(down, box, geom) == 2  # both hand tips, y axis, one frame
    assert collision_points(np.repeat(down, 5, axis=0), box, geom) == 10
    roomy = Box((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    assert collision_points(down, roomy, geom) == 0
    clamped = box.clamp(pts[0, :, 1:].reshape(6, 3))
    assert box.count(clamped) == 0


def test_boundary_config():
    with pytest.raises(ConfigError, match="below upper"):
        Box((0.0, 0.0, 0.0), (1.0, -1.0, 1.0))
    assert boundary_from_dict(DEFAULT_BOUNDARY.to_dict()) == DEFAULT_BOUNDARY
    with pytest.raises(ConfigError, match="unknown boundary kind"):
        boundary_from_dict({"kind": "sphere"})


def test_smoothness_on_limb_vectors():
    t = np.arange(90) / 30
    v = np.tile([0.0, -1.0, 0.0], 6)[None, :].repeat(90, 0)
    v[:, 12] = 0.5 * np.sin(2 * np.pi * t)
    v[:, 13] = -np.sqrt(1 - v[:, 12] ** 2)
    s = smoothness(v, 30.0)
    assert set(s) == {"ldlj", "sparc"} and s["sparc"] < 0


def test_running_jerk_and_window_match_the_batch_versions():
    y = np.random.default_rng(0).normal(size=(200, 18))
    rj = RunningJerk()
    for row in y:
        rj.add(row)
    assert rj.value == pytest.approx(jerk_index(y))
    w = Window(size=50)
    for k in range(120):
        w.add(float(k))
    assert len(w) == 50 and sorted(w.values()) == list(range(70, 120))


def test_running_jerk_of_a_stream_at_twice_the_rate_is_per_frame_of_the_papers():
    # the same smooth motion sampled at 60 Hz: per sample its jerk index is an eighth of the 30 Hz one's; every
    # other sample, it is that
    def motion(hz: float) -> np.ndarray:
        t = np.arange(int(6 * hz)) / hz
        return np.stack([np.sin(2 * np.pi * 0.8 * t), np.cos(2 * np.pi * 0.5 * t) * 0.7], axis=1)

    ref = jerk_index(motion(30.0))
    rj = RunningJerk(every=2)
    for row in motion(60.0):
        rj.add(row)
    assert rj.value == pytest.approx(ref, rel=1e-9)
    assert jerk_index(motion(60.0)) < 0.2 * ref


def test_lag_frames_finds_a_delay_that_dtw_hides():
    from shared.metrics import lag_frames, mse, mse_dtw

    t = np.arange(300) / 30
    y = np.stack([np.sin(2 * np.pi * 0.7 * t), np.cos(2 * np.pi * 0.4 * t)], axis=1)
    late = np.concatenate([np.repeat(y[:1], 6, axis=0), y[:-6]])  # y delayed by 6 frames
    assert lag_frames(late, y, 25) == 6 and lag_frames(y, late, 25) == -6 and lag_frames(y, y) == 0
    assert mse_dtw(late, y, 25) < 0.1 * mse(late, y)
