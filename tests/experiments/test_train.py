import numpy as np

from experiments.train import TrainConfig, run
from shared.models.bundle import Models
from shared.models.encoder import EncoderConfig
from shared.models.fit_encoder import EncoderTrainConfig


def test_a_pair_repooled_from_a_shipped_one_keeps_its_weights_and_refits_its_statistics(tmp_path):
    recency = EncoderConfig(pooling="recency", recency_half_life_frames=2.0)
    cfg = TrainConfig(synthetic_clips=3, face=False, search=False, encoder_from="synthetic", decoder_from="synthetic",
                      encoder=EncoderTrainConfig(encoder=recency), out=tmp_path, name="g")
    report = run(cfg)
    assert report["decoder_final"]["val_mse_dtw"] < report["decoder_final"]["val_mse_dtw_mean_pose"]
    source, pair = Models.load("synthetic"), Models.load(str(tmp_path / "g"))
    enc = pair.gesture_encoder
    assert (enc.config.pooling, enc.config.recency_half_life_frames) == ("recency", 2.0)
    np.testing.assert_array_equal(enc.w_spatial, source.gesture_encoder.w_spatial)
    np.testing.assert_array_equal(pair.decoder.w_gates, source.decoder.w_gates)
    assert not np.allclose(enc.style_std.std, source.gesture_encoder.style_std.std)
    assert pair.decoder.meta["decoder_from"] == "synthetic"
