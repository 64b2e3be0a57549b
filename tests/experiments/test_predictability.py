"""`plbm-lab predictability`: the jerk's split by window and the fitted bound on prediction."""

from __future__ import annotations

import numpy as np

from experiments.paper import paper_sequences
from experiments.predictability import jerk_shares, predictability, run_predictability, window_kinds
from shared.models.bundle import Models


class _Identity:
    def apply(self, x: np.ndarray) -> np.ndarray:
        return x


def test_each_window_of_the_third_difference_is_fresh_a_gap_or_a_return():
    received = np.array([1, 1, 0, 1, 1, 1, 1, 0, 0, 0], dtype=bool)
    assert list(window_kinds(received)) == ["return", "return", "return", "fresh", "gap", "gap", "gap"]


def test_a_step_where_frames_return_is_all_of_the_jerk():
    t = np.arange(20, dtype=float)[:, None]
    signal = np.hstack([0.1 * t, -0.2 * t])  # a straight line: no jerk of its own
    received = np.ones(20, dtype=bool)
    received[8:11] = False
    signal[11:] += 0.05  # the first received pose after the gap is off the line the fill went on: a snap
    shares = jerk_shares(signal, received)
    assert shares["return"] > 1 - 1e-9 and shares["fresh"] < 1e-9 and shares["gap"] < 1e-9


def test_the_bound_predicts_what_a_linear_recursion_makes_and_a_filter_does_not():
    # poses made by a linear recursion (damped oscillations): the fitted predictor is exact, the Kalman filter is not
    rng = np.random.default_rng(0)
    clips = []
    for _ in range(3):
        t = np.arange(120)
        phase, freq = rng.uniform(0, 2 * np.pi, 18), rng.uniform(0.05, 0.2, 18)
        clips.append(np.cos(freq * t[:, None] + phase) * np.exp(-0.002 * t[:, None]))
    out = predictability(clips[:2], _Identity(), horizons=(1, 3), lags=4, fit_clips=clips[2:])
    for row in out.values():
        assert row["oracle_over_kalman_l1"] < 0.05 and row["oracle_over_kalman_mse"] < 0.01
        assert row["kalman_l1"] > 0 and row["fitted_over_kalman_l1"] < 0.1  # fitted on the third clip: as good


def test_predictability_runs_on_sequences(tmp_path):
    m = Models.load()
    seqs = paper_sequences(m, max_sequences=2, seconds=6)
    out = run_predictability(m, seqs, p_connect=0.5, replicas=1, lags=4, out=tmp_path)
    for shares in out["results"]["jerk_share"].values():
        assert abs(sum(shares.values()) - 1.0) < 1e-3 and shares["return"] > 0.3
    assert set(out["results"]["horizons"]) == {"1", "2", "3"} and len(out["sequences"]) == 2
    assert (tmp_path / "predictability.json").is_file() and (tmp_path / "predictability.csv").is_file()
