import numpy as np
import pytest
import torch

from shared.features import Standardizer
from shared.models.checkpoint import CheckpointError
from shared.models.decoder import Decoder, DecoderConfig
from shared.models.encoder import Encoder
from shared.models.fit_decoder import DecoderNet, DecoderTrainConfig, Sequences, dtw_aligned_loss, fit_decoder


@pytest.fixture(scope="module")
def net():
    rng = np.random.default_rng(0)
    std = Standardizer(rng.normal(0, 0.3, 18), rng.uniform(0.2, 0.6, 18))
    torch.manual_seed(0)
    return DecoderNet(DecoderConfig(n_style=8, hidden=16), std)


def test_numpy_decoder_equals_torch_network(net):
    dec = net.export()
    rng = np.random.default_rng(1)
    ctx = rng.normal(size=(3, 5, 18))
    z = rng.normal(size=(3, 12, 8))
    with torch.no_grad():
        want = net(torch.as_tensor(ctx, dtype=torch.float32), torch.as_tensor(z, dtype=torch.float32)).numpy()
    for k in range(3):
        got = dec.rollout(dec.init_state(ctx[k]), z[k][None], 12)[0]
        np.testing.assert_allclose(got, want[k], atol=1e-4)


def test_outputs_are_unit_limb_vectors(net):
    dec = net.export()
    out = dec.decode(np.zeros((20, 8)), np.zeros((5, 18)))
    v = dec.pose_std.invert(out).reshape(20, 6, 3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), 1.0, atol=1e-5)  # float32 inference


def test_step_and_rollout_agree_and_rollout_leaves_state(net):
    dec = net.export()
    rng = np.random.default_rng(2)
    state = dec.init_state(rng.normal(size=(5, 18)))
    zs = rng.normal(size=(4, 8))
    before = state.copy()
    rolled = dec.rollout(state, zs, 6)
    np.testing.assert_array_equal(state.h, before.h)
    assert rolled.shape == (4, 6, 18)
    steps = np.stack([dec.step(state, zs[2]) for _ in range(6)])
    np.testing.assert_allclose(steps, rolled[2], atol=1e-5)


def test_dtw_loss_is_zero_for_a_time_warp_and_has_gradient():
    t = torch.linspace(0, 6, 40)
    truth = torch.stack([torch.sin(t), torch.cos(t)], -1)[None]
    warped = torch.stack([torch.sin(t - 0.6), torch.cos(t - 0.6)], -1)[None].requires_grad_(True)
    loss = dtw_aligned_loss(warped, truth, band_frames=10)
    assert float(loss.detach()) < 0.3 * float(((warped - truth) ** 2).mean().detach())
    loss.backward()
    assert warped.grad is not None


def test_short_training_reduces_loss_and_round_trips(tmp_path):
    t = np.arange(300) / 30
    poses = [np.tile(np.sin(2 * np.pi * f * t)[:, None], (1, 18)) * 0.8 for f in (0.5, 1.0, 1.5, 2.0)]
    styles = [np.tile(np.eye(4)[k], (300, 1)) for k in range(4)]
    data = Sequences(poses, styles)
    cfg = DecoderTrainConfig(decoder=DecoderConfig(hidden=16), steps=60, batch_size=8, rollout_frames=(10, 30))
    dec, curve = fit_decoder(data, data, Standardizer(np.zeros(18), np.ones(18)), cfg)
    assert np.mean([r["loss"] for r in curve[-10:]]) < np.mean([r["loss"] for r in curve[:10]])
    assert "val_mse_dtw" in curve[-1]
    path = dec.save(tmp_path / "d.decoder.npz")
    back = Decoder.from_checkpoint(path)
    np.testing.assert_allclose(back.w_gates, dec.w_gates)
    with pytest.raises(CheckpointError, match="a 'plbm-decoder' checkpoint, expected 'plbm-encoder'"):
        Encoder.from_checkpoint(path)


def test_out_of_range_training_flags_are_clear_errors():
    import pytest

    from shared.errors import ConfigError

    for kw, message in (({"steps": 0}, "--decoder.steps"), ({"rollout_frames": (50, 20)}, "--decoder.rollout-frames"),
                        ({"lr": 0.0}, "--decoder.lr"), ({"hold_style_prob": 1.5}, "--decoder.hold-style-prob")):
        with pytest.raises(ConfigError, match=message):
            DecoderTrainConfig(**kw)
