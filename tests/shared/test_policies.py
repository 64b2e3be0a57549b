import numpy as np

from shared.boundary import Box
from shared.features import renormalize
from shared.policies import (
    POLICIES,
    ConstantVelocityKalman,
    GapPredictors,
    GaussianProcessBank,
    HoldLastPose,
    KalmanBank,
    LinearExtrapolation,
    OneEuroHold,
    ReactiveClamp,
    RedundantPlayout,
)


def _stream(n=60):
    t = np.arange(n) / 30
    x = np.tile([0.0, -1.0, 0.0], 6)[None].repeat(n, 0)
    x[:, 12] = 0.5 * np.sin(2 * np.pi * t)
    return renormalize(x)


def test_hold_repeats_last_received():
    x = _stream()
    got = HoldLastPose(x[0]).run(x, np.array([True, False, False] * 20))
    np.testing.assert_array_equal(got[1], x[0])
    np.testing.assert_array_equal(got[3], x[3])


def test_extrapolation_continues_velocity_and_kalman_tracks():
    x = _stream()
    mask = np.ones(60, dtype=bool)
    mask[20:23] = False
    ext = LinearExtrapolation(x[0]).run(x, mask)
    hold = HoldLastPose(x[0]).run(x, mask)
    assert np.abs(ext[20:23] - x[20:23]).mean() < np.abs(hold[20:23] - x[20:23]).mean()
    kal = ConstantVelocityKalman(x[0]).run(x, np.ones(60, dtype=bool))
    assert np.abs(kal[10:] - x[10:]).max() < 0.05
    assert set(POLICIES) == {"hold", "extrapolate", "kalman", "one_euro", "redundant"}
    for out in (ext, kal):
        np.testing.assert_allclose(np.linalg.norm(out.reshape(-1, 6, 3), axis=-1), 1.0, atol=1e-9)


def test_reactive_clamp_holds_the_arm_that_leaves():
    down = np.tile([0.0, -1.0, 0.0], 6)
    box = Box((-1, -0.55, -1), (1, 1, 1))  # the hanging hand tips (y = -0.60) are outside
    inside = np.tile([0.0, -0.7071, 0.7071], 6)
    clamp = ReactiveClamp(box, renormalize(inside))
    out, clamped = clamp(down)
    assert clamped and np.allclose(out, renormalize(inside))
    half = renormalize(inside).copy()
    half[9:] = down[9:]
    out, clamped = clamp(half)
    assert clamped and np.allclose(out[:9], half[:9]) and np.allclose(out[9:], renormalize(inside)[9:])


def test_one_euro_smooths_jitter_and_follows_fast_motion():
    rng = np.random.default_rng(0)
    x = _stream(300)
    noisy = renormalize(x + rng.normal(0, 0.02, x.shape))
    every = np.ones(300, dtype=bool)
    smooth = OneEuroHold(noisy[0], min_cutoff_hz=1.0, beta=1.0).run(noisy, every)
    assert np.abs(smooth[30:] - x[30:]).mean() < np.abs(noisy[30:] - x[30:]).mean()  # removes sensor noise
    fast = OneEuroHold(noisy[0], min_cutoff_hz=1.0, beta=10.0).run(noisy, every)
    slow = OneEuroHold(noisy[0], min_cutoff_hz=0.1, beta=0.0).run(noisy, every)
    assert np.abs(fast[30:] - x[30:]).mean() < np.abs(slow[30:] - x[30:]).mean()  # the speed term cuts the lag
    np.testing.assert_allclose(np.linalg.norm(fast.reshape(-1, 6, 3), axis=-1), 1.0, atol=1e-9)


def test_redundant_playout_recovers_a_single_loss_one_frame_late():
    x = _stream()
    mask = np.ones(60, dtype=bool)
    mask[10] = False  # frame 10's own packet is lost; packet 11 carries it
    mask[30:33] = False  # three in a row: frame 30 is carried by 31 and 32, lost too; frame 32 by packet 33
    out = RedundantPlayout(x[0], redundancy=3, delay_frames=1).run(x, mask)
    np.testing.assert_array_equal(out[11], x[10])  # played one frame late
    np.testing.assert_array_equal(out[5], x[4])
    np.testing.assert_array_equal(out[31], out[30])  # frame 30 never came in time: held
    np.testing.assert_array_equal(out[33], x[32])
    np.testing.assert_array_equal(out[0], x[0])


def _fill(x, received, decoded, noise=0.0, seed=0):
    """GapPredictors over a stream: received frames scored and taken in, lost ones filled; (fill, weights seen)."""
    rng = np.random.default_rng(seed)
    seen = renormalize(x + noise * rng.normal(size=x.shape))  # what the tracker delivers
    g = GapPredictors(seen[0], process_noise=1e-2, measurement_noise=(1e-5, 1e-1), error_frames=45)
    out, weights = [], []
    for t in range(len(x)):
        if received[t]:
            out.append(renormalize(g.received(seen[t], decoded[t])))
        else:
            out.append(renormalize(g.lost(decoded[t])))
            weights.append(g.weights.copy())
    return np.array(out), np.array(weights), seen


def test_the_gap_fill_weights_the_predictor_that_predicted_best():
    """A clean tracker: the prediction of the Kalman filter that trusts it weighs most, the fill follows the motion
    through short gaps better than holding, and a received pose is followed as it is. A noisy one on a still arm:
    that filter weighs little, the fill stays nearer than its extrapolation of the noise, and received poses are
    smoothed. With one error for every gap length the weights stay fixed within a gap."""
    x = _stream(150)
    received = np.random.default_rng(1).random(150) < 0.5
    received[:20] = True
    hold = HoldLastPose(x[0]).run(x, received)
    decoded = np.roll(x, 3, axis=0)  # a decoder three frames behind
    fill, w, _ = _fill(x, received, decoded)
    lost = ~received
    assert np.mean((fill[lost] - x[lost]) ** 2) < 0.5 * np.mean((hold[lost] - x[lost]) ** 2)
    assert np.median(w[:, 1]) > 0.9  # the filter that trusts the tracker
    assert np.abs(fill[received][20:] - x[received][20:]).max() < 0.01  # a clean pose followed as it is
    still = np.repeat(x[:1], 150, axis=0)
    fill, w, seen = _fill(still, received, still, noise=0.02)
    kalman = ConstantVelocityKalman(still[0], 1e-2, 1e-5).run(seen, received)
    assert np.mean((fill[lost] - still[lost]) ** 2) < 0.5 * np.mean((kalman[lost] - still[lost]) ** 2)
    assert np.median(w[:, 1]) < 0.1
    late = received & (np.arange(150) >= 40)  # a noisy pose smoothed: nearer the still arm than the tracker's
    assert np.mean((fill[late] - still[late]) ** 2) < 0.7 * np.mean((seen[late] - still[late]) ** 2)
    gaps = np.flatnonzero(lost[1:] & lost[:-1])  # consecutive lost ticks share their gap's weights
    k = np.cumsum(lost)[gaps + 1] - 1
    np.testing.assert_array_equal(w[k], w[k - 1])


def test_the_gap_fill_weights_each_gap_length_by_the_predictor_that_predicted_it_best():
    """A fast oscillation, received with gaps of six frames: one tick ahead the filter that trusts the tracker
    predicts best, six ahead its extrapolation overshoots and holding the last pose is nearer. Each gap length keeps
    its own errors, and through a gap the weights move from the one-tick ones towards the long gap's, a step a tick."""
    t = np.arange(400)
    x = np.tile([0.0, -1.0, 0.0], 6)[None].repeat(400, 0)
    x[:, 0] += 0.6 * np.sin(2 * np.pi * t / 14)
    x[:, 3] += 0.6 * np.cos(2 * np.pi * t / 14)
    x = renormalize(x)
    received = np.ones(400, dtype=bool)
    for start in range(30, 390, 12):
        received[start : start + 6] = False
    g = GapPredictors(x[0], process_noise=1e-2, measurement_noise=(1e-5, 1e-1), error_frames=45, horizons=4,
                      weight_rate=0.3)
    decoded = np.roll(x, 3, axis=0)  # a decoder three frames behind
    hold_weight = []
    for k in range(400):
        if received[k]:
            g.received(x[k], decoded[k])
        else:
            g.lost(decoded[k])
            hold_weight.append(g.weights[-1])
    assert np.argmax(g._weights(1)) == 1 and np.argmax(g._weights(4)) == 3  # the filter; the hold
    last_gap = np.array(hold_weight[-6:])
    np.testing.assert_allclose(last_gap[:3], last_gap[0])  # lengths 2 and 3 never scored: the one-tick weights
    assert np.all(np.diff(last_gap[2:]) > 0) and last_gap[-1] < g._weights(4)[-1]  # gliding towards the hold


def test_the_gaussian_process_predicts_a_still_pose_as_it_is_and_a_motion_from_the_poses_that_came():
    """A pose at rest is predicted as it is (the constant in its kernel: the level is free); a smooth motion is
    predicted one tick ahead from whichever of the last ticks' poses were received, far better than holding the last
    and better than extrapolating it at constant velocity. In the gap fill's bank, on that clean motion, a Gaussian
    process takes the weight."""
    x = _stream(150)
    still = GaussianProcessBank(x[0], (4.0,))
    for _ in range(5):
        still.tick(x[0])
    np.testing.assert_allclose(still.predict()[0], x[0], atol=1e-6)
    received = np.random.default_rng(3).random(150) < 0.6
    received[:10] = True
    gp = GaussianProcessBank(x[0], (6.0,))
    ticks = [0]
    errors: dict[str, list[float]] = {"gp": [], "hold": [], "velocity": []}
    for t in range(1, 150):
        predicted = gp.predict()[0]
        if received[t]:
            a, b = ticks[-1], ticks[-2] if len(ticks) > 1 else ticks[-1]
            velocity = (x[a] - x[b]) / max(a - b, 1)
            errors["gp"].append(float(np.abs(predicted - x[t]).max()))
            errors["hold"].append(float(np.abs(x[a] - x[t]).max()))
            errors["velocity"].append(float(np.abs(x[a] + (t - a) * velocity - x[t]).max()))
            ticks.append(t)
        gp.tick(x[t] if received[t] else None)
    assert np.mean(errors["gp"][10:]) < 0.2 * np.mean(errors["hold"][10:])
    assert np.mean(errors["gp"][10:]) < 0.7 * np.mean(errors["velocity"][10:])
    g = GapPredictors(x[0], process_noise=1e-2, measurement_noise=(1e-5, 1e-1), error_frames=45,
                      gp_ells=(3.0, 6.0))
    decoded = np.roll(x, 3, axis=0)  # a decoder three frames behind
    for t in range(150):
        g.received(x[t], decoded[t]) if received[t] else g.lost(decoded[t])
    assert np.argmax(g._weights(1)) >= 4  # decoder, two filters, hold, then the processes


def _reference_kalman(initial, q, r, poses, received):
    """A constant-velocity Kalman filter written out per feature with its full (2, 2, F) covariance: what the bank's
    one 2 x 2 per filter must reproduce."""
    f = np.array([[1.0, 1.0], [0.0, 1.0]])
    x = np.stack([np.asarray(initial, dtype=float), np.zeros(len(initial))])
    p = np.tile(np.eye(2)[:, :, None], (1, 1, len(initial)))
    qm = q * np.array([[0.25, 0.5], [0.5, 1.0]])
    out = []
    for pose, ok in zip(poses, received, strict=True):
        x = f @ x
        p = np.einsum("ij,jkf,lk->ilf", f, p, f) + qm[:, :, None]
        if ok:
            gain = p[:, 0] / (p[0, 0] + r)
            x = x + gain * (pose - x[0])
            p = p - gain[:, None] * p[0][None]
        out.append(x.copy())
    return np.asarray(out)


def test_the_kalman_bank_runs_each_filter_as_one_alone_would():
    rng = np.random.default_rng(3)
    poses = renormalize(np.cumsum(rng.normal(size=(120, 18)) * 0.05, axis=0) + 1.0)
    received = rng.random(120) > 0.3
    noises = (1e-5, 1e-3, 3e-2, 1e-1)
    bank = KalmanBank(poses[0], 1e-2, noises)
    states = []
    for pose, ok in zip(poses, received, strict=True):
        estimate = bank.tick(pose if ok else None)
        assert np.array_equal(estimate, bank.x[:, 0])  # what tick returns is the position, and a copy of it
        estimate += 1.0
        states.append(bank.x.copy())
    states = np.asarray(states)  # (T, K, 2, F)
    for k, r in enumerate(noises):
        np.testing.assert_allclose(states[:, k], _reference_kalman(poses[0], 1e-2, r, poses, received), atol=1e-12)
    single = ConstantVelocityKalman(poses[0], 1e-2, 3e-2)
    np.testing.assert_allclose(single.run(poses, received),
                               renormalize(_reference_kalman(poses[0], 1e-2, 3e-2, poses, received)[:, 0]),
                               atol=1e-12)


def _reference_kriging(ago, ell, poses, noise=1e-5):
    """Ordinary kriging with a squared-exponential kernel, written out for one length scale: the prediction from
    the samples `ago` ticks before it."""
    x = -np.asarray(ago, dtype=float)
    n = len(x)
    a = np.ones((n + 1, n + 1))
    a[:n, :n] = np.exp(-np.subtract.outer(x, x) ** 2 / (2 * ell**2)) + noise * np.eye(n)
    a[n, n] = 0.0
    w = np.linalg.solve(a, np.r_[np.exp(-(x**2) / (2 * ell**2)), 1.0])[:n]
    return w @ np.asarray(poses)


def test_the_gaussian_process_bank_predicts_as_each_length_scale_alone():
    rng = np.random.default_rng(4)
    poses = renormalize(np.cumsum(rng.normal(size=(60, 18)) * 0.05, axis=0) + 1.0)
    ells = (3.0, 4.0, 6.0, 8.0)
    bank = GaussianProcessBank(poses[0], ells, lags=8)
    ticks, kept = [0], [poses[0]]
    for t, pose in enumerate(poses[1:], start=1):
        got = bank.predict()
        for e, ell in enumerate(ells):
            np.testing.assert_allclose(got[e], _reference_kriging([t - k for k in ticks], ell, kept), atol=1e-12)
        if t % 3:  # every third pose lost
            bank.tick(pose)
            ticks, kept = [*ticks, t][-8:], [*kept, pose][-8:]
        else:
            bank.tick(None)
