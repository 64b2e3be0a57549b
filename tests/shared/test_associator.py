import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from shared.associator import Associator, AssociatorConfig
from shared.errors import ConfigError
from shared.models.checkpoint import CheckpointError

CFG = AssociatorConfig(sizes=(4, 4, 6))


def _clusters(rng, n_per=50):
    centers = [(rng.normal(0, 3, 4), rng.normal(0, 3, 4), rng.normal(0, 3, 6)) for _ in range(3)]
    data = []
    for _ in range(n_per):
        for k, (a, b, g) in enumerate(centers):
            data.append((k, a + rng.normal(0, 0.05, 4), b + rng.normal(0, 0.05, 4), g + rng.normal(0, 0.05, 6)))
    return centers, data


def test_learns_clusters_and_recalls_the_missing_channel():
    rng = np.random.default_rng(0)
    centers, data = _clusters(rng)
    a = Associator(CFG)
    for _, x, y, z in data:
        a.learn([x, y, z])
    assert a.n == 3  # one node per co-occurring cluster
    assert (a.hits == 50).all()
    for a_c, b_c, g_c in centers:
        r = a.recall({"face_operator": a_c, "face_audience": b_c})
        np.testing.assert_allclose(r.vector, g_c, atol=0.05)


def test_blended_recall_weighs_the_nodes_by_how_well_they_match():
    a = Associator(CFG)
    face, other = np.zeros(4), np.full(4, 0.05)
    a.learn([face, face, np.zeros(6)])
    a.learn([face, np.full(4, 3.0), np.ones(6)])  # a node that matches the operator's face alone, less well
    seen = {"face_operator": face, "face_audience": other}
    best = a.recall(seen, prune=False)
    np.testing.assert_allclose(best.vector, np.zeros(6))  # the paper's: the best node's gesture
    act = [float(np.exp(-np.sqrt(np.mean((b - other) ** 2)))) for b in (face, np.full(4, 3.0))]  # eq. (18)
    for beta in (1.0, 10.0):
        blend = a.recall(seen, prune=False, sharpness=beta)
        share = (act[1] / act[0]) ** beta / (1 + (act[1] / act[0]) ** beta)
        np.testing.assert_allclose(blend.vector, np.full(6, share), rtol=1e-5)
        assert blend.node == best.node and blend.activation == pytest.approx(best.activation)
    assert a.recall(seen, prune=False, sharpness=1e6).vector == pytest.approx(np.zeros(6))
    with pytest.raises(ConfigError, match="sharpness"):
        a.recall(seen, sharpness=0.0)


def test_slow_recoding_is_a_running_mean():
    a = Associator(CFG)
    xs = [np.full(4, v) for v in (1.0, 1.1, 0.9)]
    for x in xs:
        a.learn([x, x, np.full(6, x[0])])
    np.testing.assert_allclose(a.weights("face_operator")[0], np.mean(xs, axis=0))


def test_vigilance_creates_nodes_and_pruning_drops_rare_ones():
    rng = np.random.default_rng(1)
    _, data = _clusters(rng, n_per=30)
    a = Associator(AssociatorConfig(sizes=(4, 4, 6), prune_hits=5))
    for _, x, y, z in data:
        a.learn([x, y, z])
    for _ in range(3):  # a few outliers, each its own node
        a.learn([rng.normal(0, 9, 4), rng.normal(0, 9, 4), rng.normal(0, 9, 6)])
    st = a.stats()
    assert st["nodes"] == 6 and st["nodes_after_pruning"] == 3 and st["pruned_fraction"] == 0.5
    r = a.recall({"face_audience": data[0][2]})
    assert r.candidates == 3
    assert a.recall({"face_audience": data[0][2]}, min_hits=1).candidates == 6  # every node takes part
    assert a.recall({"face_audience": data[0][2]}, min_hits=31).candidates == 6  # none seen that often: all
    assert a.prune() == 3 and a.n == 3


def test_bad_inputs_are_clear_errors():
    a = Associator(CFG)
    with pytest.raises(ConfigError, match="takes 4 values"):
        a.learn([np.zeros(3), np.zeros(4), np.zeros(6)])
    with pytest.raises(ConfigError, match="NaN"):
        a.learn([np.full(4, np.nan), np.zeros(4), np.zeros(6)])
    with pytest.raises(ConfigError, match="unknown channel"):
        a.learn([np.zeros(4), np.zeros(4), np.zeros(6)])
        a.recall({"voice": np.zeros(4)})
    assert Associator(CFG).recall({"face_operator": np.zeros(4)}) is None
    with pytest.raises(ConfigError, match="vigilance"):
        AssociatorConfig(vigilance=(0.5, 1.5, 0.5))


def test_save_load_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    _, data = _clusters(rng, 10)
    a = Associator(CFG)
    for _, x, y, z in data:
        a.learn([x, y, z])
    b = Associator.load(a.save(tmp_path / "a.npz"))
    np.testing.assert_array_equal(b.weights("gesture"), a.weights("gesture"))
    np.testing.assert_array_equal(b.hits, a.hits)
    b.learn([data[0][1], data[0][2], data[0][3]])  # and it keeps learning
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError):
        Associator.load(tmp_path / "bad.npz")


def test_kill_mid_write_never_corrupts(tmp_path):
    """A writer killed with SIGKILL while saving in a loop leaves a loadable file every time."""
    path = tmp_path / "a.npz"
    a = Associator(AssociatorConfig(sizes=(4, 4, 6), max_nodes=200_000))
    rng = np.random.default_rng(3)
    for _ in range(2000):
        a.learn([rng.normal(0, 9, 4), rng.normal(0, 9, 4), rng.normal(0, 9, 6)])
    a.save(path)
    code = (f"import numpy as np; from shared.associator import Associator\n"
            f"a = Associator.load({str(path)!r})\n"
            f"while True: a.save({str(path)!r})\n")
    for delay in (0.3, 0.45, 0.6):
        p = subprocess.Popen([sys.executable, "-c", code], cwd=os.getcwd())
        try:
            import time

            time.sleep(delay)
        finally:
            p.send_signal(signal.SIGKILL)
            p.wait()
        assert Associator.load(path).n == 2000
