import numpy as np
import pytest

from shared.errors import DataError
from shared.timeseries import fill_gaps, resample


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
