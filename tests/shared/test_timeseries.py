import numpy as np
import pytest

from shared.errors import DataError
from shared.timeseries import StreamResampler, fill_gaps, resample


def test_resample_irregular_timestamps_onto_grid():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.02, 0.05, 200))  # jittered ~30 Hz
    x = np.stack([2.0 * t + 1.0, -t], axis=-1)
    grid, y = resample(t, x, 30.0)
    np.testing.assert_allclose(np.diff(grid), 1 / 30.0)
    np.testing.assert_allclose(y[:, 0], 2.0 * grid + 1.0, atol=1e-9)
    assert grid[-1] <= t[-1] + 1e-9


def test_resample_rejects_backwards_time():
    with pytest.raises(DataError, match="backwards"):
        resample(np.array([0.0, 0.2, 0.1]), np.zeros((3, 2)), 30.0)


def test_fill_gaps_interpolates_and_holds_edges():
    x = np.array([np.nan, 1.0, np.nan, 3.0, np.nan])
    np.testing.assert_allclose(fill_gaps(x), [1.0, 1.0, 2.0, 3.0, 3.0])


def test_a_stream_at_the_grids_rate_passes_through_one_frame_each_despite_jitter():
    r = StreamResampler(30.0)
    jitter = np.random.default_rng(0).uniform(-0.005, 0.005, 300)  # a camera's capture times, +-5 ms
    out = [r.push(k / 30 + jitter[k], np.array([float(k)])) for k in range(300)]
    assert all(len(o) == 1 for o in out) and [float(o[0, 0]) for o in out] == list(range(300))


def test_a_slower_stream_is_interpolated_onto_the_grid_as_it_comes():
    r = StreamResampler(30.0)
    out = [r.push(k / 15, np.array([k / 15, 2.0 * k])) for k in range(90)]  # 15 fps: two grid points a frame
    assert len(out[0]) == 1 and all(len(o) == 2 for o in out[1:])
    points = np.concatenate(out)
    assert np.allclose(points[:, 0], np.arange(len(points)) / 30)  # the values at the grid's own times
    assert np.allclose(points[:, 1], 30.0 * points[:, 0])
    fast = StreamResampler(30.0)
    assert sum(len(fast.push(k / 60, np.zeros(2))) for k in range(120)) == 60  # 60 fps: every other frame


def test_the_grid_starts_again_after_a_gap_and_makes_nothing_up_across_it():
    r = StreamResampler(30.0, max_gap_s=0.5)
    r.push(0.0, np.array([0.0]))
    assert len(r.push(1 / 30, np.array([1.0]))) == 1
    after = r.push(2.0, np.array([5.0]))  # 2 s later (the person left the picture)
    assert after.tolist() == [[5.0]]
    assert r.push(2.0 + 1 / 30, np.array([6.0])).tolist() == [[6.0]]
    assert r.push(1.0, np.array([7.0])).tolist() == [[7.0]]  # time went back: a new start, not a crash
