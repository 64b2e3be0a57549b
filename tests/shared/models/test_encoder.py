import numpy as np
import pytest

from shared.data.synth_gestures import gesture_corpus
from shared.models.checkpoint import CheckpointError
from shared.models.encoder import Encoder, EncoderConfig
from shared.models.fit_encoder import EncoderTrainConfig, fit_encoder, objective, repooled, windows_of
from shared.models.rbm import RBM, RBMConfig


@pytest.fixture(scope="module")
def small_encoder():
    clips = gesture_corpus(seed=0, n_clips=3)
    cfg = EncoderTrainConfig(spatial=RBMConfig(n_hidden=16, epochs=3), temporal=RBMConfig(n_hidden=12, hidden="relu",
                             epochs=3), max_windows=3000)
    return fit_encoder([c.features() for c in clips], cfg), clips


def test_rbm_learns_to_reconstruct():
    rng = np.random.default_rng(0)
    basis = rng.normal(size=(3, 10))
    data = rng.normal(size=(2000, 3)) @ basis
    data = (data - data.mean(0)) / data.std(0)
    rbm = RBM(10, RBMConfig(n_hidden=8, epochs=30, lr=0.005))
    errors = rbm.fit(data)
    assert errors[-1] < 0.5 * errors[0]


def test_an_rbm_starts_from_its_seed():
    cfg = RBMConfig(n_hidden=4)
    assert np.array_equal(RBM(6, cfg, seed=3).w, RBM(6, cfg, seed=3).w)
    assert not np.array_equal(RBM(6, cfg, seed=3).w, RBM(6, cfg, seed=4).w)


def test_stream_matches_batch_windows(small_encoder):
    enc, clips = small_encoder
    feats = clips[0].features()[:200]
    z_stream = enc.encode_sequence(feats)
    t = enc.config.window_frames
    z_batch = enc.encode(windows_of([feats], t))  # window ending at frame t-1, t, ...
    np.testing.assert_allclose(z_stream[t - 1 :], z_batch, atol=1e-9)
    assert z_stream.shape == (200, enc.style_size)


def test_recency_pooling_streams_as_it_pools_and_weighs_the_newest_most(small_encoder):
    enc, clips = small_encoder
    feats = [c.features() for c in clips]
    recent = repooled(enc, EncoderConfig(pooling="recency", recency_half_life_frames=3.0), feats)
    w = recent.config.pool_weights
    assert w.sum() == pytest.approx(1.0) and np.all(np.diff(w) > 0) and w[-1] / w[-4] == pytest.approx(2.0)
    np.testing.assert_array_equal(recent.w_temporal, enc.w_temporal)
    z = recent.encode(windows_of(feats, recent.config.window_frames, stride=4))
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-6)  # its statistics refit: z standardized again
    t = recent.config.window_frames
    z_stream = recent.encode_sequence(feats[0][:200])
    np.testing.assert_allclose(z_stream[t - 1 :], recent.encode(windows_of([feats[0][:200]], t)), atol=1e-9)
    assert repooled(enc, EncoderConfig(), feats) is enc


def test_styles_are_standardized_and_separate_styles(small_encoder):
    enc, clips = small_encoder
    z = np.concatenate([enc.encode_sequence(c.features()) for c in clips])
    assert abs(z.mean()) < 0.5 and 0.3 < z.std() < 2.0
    score = objective(enc, [c.features() for c in clips], [c.labels for c in clips])
    assert set(score) == {"intra_inter_ratio", "temporal_recon", "sparsity", "objective"}
    assert score["intra_inter_ratio"] < 1.0


def test_checkpoint_round_trip_and_errors(small_encoder, tmp_path):
    enc, clips = small_encoder
    path = enc.save(tmp_path / "g.encoder.npz")
    back = Encoder.from_checkpoint(path)
    x = clips[0].features()[:60]
    np.testing.assert_allclose(back.encode_sequence(x), enc.encode_sequence(x))
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        Encoder.from_checkpoint(tmp_path / "missing.encoder.npz")
    bad = tmp_path / "bad.encoder.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(CheckpointError, match="not a readable checkpoint") as err:
        Encoder.from_checkpoint(bad)
    assert "not an .npz archive" in str(err.value) and "pickle" not in str(err.value)  # not numpy's advice


def test_config_checks():
    with pytest.raises(AssertionError, match="conv_frames"):
        EncoderConfig(conv_frames=30, window_frames=25)
