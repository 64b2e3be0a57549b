import numpy as np
import pytest

from shared.errors import ConfigError
from shared.loss import Bernoulli, GilbertElliott, Impairments, NoLoss, make_loss, uniform


def test_uniform_is_a_pure_function():
    assert uniform(1, 2, 3) == uniform(1, 2, 3)
    assert uniform(1, 2, 3) != uniform(1, 2, 4)
    u = [uniform(0, 9, k) for k in range(5000)]
    assert 0.48 < np.mean(u) < 0.52


def test_bernoulli_rate_and_reproducibility():
    m = Bernoulli(0.3, seed=4)
    drops = [m.dropped(7, k) for k in range(10000)]
    assert 0.28 < np.mean(drops) < 0.32
    assert drops == [Bernoulli(0.3, seed=4).dropped(7, k) for k in range(10000)]
    assert drops != [Bernoulli(0.3, seed=5).dropped(7, k) for k in range(10000)]


def test_gilbert_elliott_bursts_and_order_independence():
    m = GilbertElliott(0.3, burst_len=8.0, seed=1)
    drops = np.array([m.dropped(3, k) for k in range(40000)])
    assert 0.25 < drops.mean() < 0.35
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, drops.astype(int), 0]) != 0))[::2]
    assert 6.0 < runs.mean() < 10.0
    backwards = GilbertElliott(0.3, burst_len=8.0, seed=1)
    assert [backwards.dropped(3, k) for k in reversed(range(500))][::-1] == list(drops[:500])


def test_impairments_delay_and_duplicates():
    m = make_loss(0.0, None, 0, delay_ms=10.0, jitter_ms=2.0, duplicate_rate=0.5)
    assert isinstance(m, Impairments)
    d = [m.decide(1, k) for k in range(2000)]
    assert all(8.0 <= x.delay_ms <= 12.0 for x in d)
    assert 0.45 < np.mean([x.duplicate for x in d]) < 0.55
    assert isinstance(make_loss(), NoLoss)


@pytest.mark.parametrize("kw", [{"loss_rate": 1.5}, {"loss_rate": -0.5}, {"loss_rate": float("nan")},
                                {"loss_rate": 0.3, "burst_len": 0.5},
                                {"delay_ms": -1.0}, {"duplicate_rate": 2.0}])
def test_bad_flags(kw):
    with pytest.raises(ConfigError):
        make_loss(**kw)


def test_netem_refuses_a_negative_duration_in_one_line(capsys):
    from netem.main import main

    assert main(["--duration-s", "-1"]) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("plbm-netem: error: --duration-s must be positive"), last


def test_require_positive_names_the_flag_and_what_none_means():
    from shared.errors import require_positive

    require_positive("--x", 1.5)
    require_positive("--x", None, "run until stopped")
    for v in (0.0, -1.0, float("nan"), float("inf"), None):
        with pytest.raises(ConfigError, match="--x must be positive"):
            require_positive("--x", v)
    with pytest.raises(ConfigError, match=r"--x must be positive \(or None to run until stopped\), got -2"):
        require_positive("--x", -2.0, "run until stopped")
