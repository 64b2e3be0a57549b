"""Reduced runs of the paper's experiments (seconds, not minutes): the same code as the full runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.association import run_association
from experiments.collision import run_collision
from experiments.dropout import reception_mask, run_dropout
from experiments.paper import SIGNALS, paper_sequences
from experiments.reconstruct import reconstruct
from shared.models.bundle import Models
from shared.search import SearchConfig


@pytest.fixture(scope="module")
def models():
    return Models.load()


@pytest.fixture(scope="module")
def seqs(models):
    return paper_sequences(models, n=2, seconds=12)


def test_reception_mask_is_bernoulli_and_seeded():
    m = reception_mask(0.3, seed=1, replica=0, frames=5000)
    assert 0.27 < m.mean() < 0.33 and m[0]
    assert (m == reception_mask(0.3, 1, 0, 5000)).all() and not (m == reception_mask(0.3, 1, 1, 5000)).all()


def test_dropout_reduced(models, seqs, tmp_path):
    r = run_dropout(models, seqs, (0.5,), replicas=1, seed=0, out=tmp_path, progress=False)
    assert set(r["results"]) == set(SIGNALS)
    assert set(r["results"]["D"]["0.5"]) == {"mse_dtw", "jerk", "ldlj", "sparc"}
    assert set(r["results"]["D"]["0.5"]["jerk"]) == {"min", "q1", "median", "q3", "max"}
    med = {s: r["results"][s]["0.5"] for s in SIGNALS}
    assert med["D"]["jerk"]["median"] < med["E"]["jerk"]["median"]
    assert med["B"]["mse_dtw"]["median"] < 0.3 * 1.0  # far below the mean pose's ~1
    for key in ("json", "csv", "fig14", "fig15"):
        assert (tmp_path / r["files"][key].split("/")[-1]).exists()
    assert json.loads((tmp_path / "dropout.json").read_text())["results"]["A"]["0.5"]["mse_dtw"]["max"] == 0.0


def test_collision_reduced(models, seqs, tmp_path):
    r = run_collision(models, seqs[:1], replicas=1, out=tmp_path, progress=False,
                      search=SearchConfig(budget_ms=None, max_iterations=6))
    res = r["results"]
    assert res["plbm"]["collision_points"]["max"] > 0
    assert res["plbm_ea"]["collision_points"]["max"] == 0
    assert res["reactive"]["collision_points"]["max"] == 0
    assert res["plbm_ea"]["jerk"]["median"] < res["reactive"]["jerk"]["median"]
    assert res["plbm_ea"]["contacts_table"]["max"] == 0
    assert r["search"]["replans"] > 0


def test_associator_reduced(models, seqs, tmp_path):
    r = run_association(models, seqs, replicas=2, out=tmp_path, progress=False)
    assert r["checks"]["recalled_beats_random_node"]
    assert r["pruning"]["nodes_before"] >= r["pruning"]["nodes_after"] > 0


def test_reconstruction_beats_the_mean_pose_and_is_smoother(models, seqs):
    for s in seqs:
        _, m = reconstruct(s.features, models.gesture_encoder, models.decoder)
        assert m["mse_dtw"] < 0.25 * m["mse_dtw_mean_pose"]
        assert m["jerk_decoded"] < m["jerk_truth"]


def test_decoder_settles_into_a_style_from_a_wrong_start(models):
    """Paper Fig. 11c: from another style's pose, the decoder takes on the style's dynamics within 2 s."""
    from shared.data.synth_gestures import GestureSynth, Segment, Subject
    from shared.metrics import mse_dtw

    enc, dec = models.gesture_encoder, models.decoder
    rng = np.random.default_rng(4)
    clips = {s: GestureSynth().clip([Segment(s, 6.0)], Subject(), rng, noisy=False).features()
             for s in ("wave_right", "circle", "shrug", "wave_both")}
    settled = 0
    for style, feats in clips.items():
        z = enc.encode_sequence(feats)
        truth = dec.pose_std.apply(feats)
        wrong = next(f for s, f in clips.items() if s != style)
        out = dec.decode(z[60:], dec.pose_std.apply(wrong[:5]))
        after = slice(60, 120)  # 2-4 s after the wrong start
        own = mse_dtw(out[after], truth[60:][after])
        others = min(mse_dtw(out[after], dec.pose_std.apply(f)[60:][after]) for s, f in clips.items() if s != style)
        settled += own < 0.5 * others
    assert settled >= 3
