import numpy as np

from shared.models.rollout_kernel import tanh32_array


def test_the_vectorized_tanh_is_tanh_to_float32_precision():
    x = np.concatenate([np.linspace(-12.0, 12.0, 400_001), [0.0, -0.0, 1e-30, 9.0, -9.0, 1e6, -1e6]]).astype(np.float32)
    got = x.copy()
    tanh32_array(got)
    err = np.abs(got.astype(np.float64) - np.tanh(x.astype(np.float64)))
    assert err.max() < 5e-7, f"largest error {err.max():.2e} at x = {x[err.argmax()]}"
    assert np.all(np.abs(got) <= 1.0)
    odd = got[: 400_001]
    np.testing.assert_array_equal(odd, -odd[::-1])  # odd, as tanh is


def test_the_vectorized_tanh_keeps_nan_and_saturates_infinities():
    got = np.array([np.nan, np.inf, -np.inf], dtype=np.float32)
    tanh32_array(got)
    assert np.isnan(got[0]) and got[1] == 1.0 and got[2] == -1.0
