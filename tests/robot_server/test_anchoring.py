from itertools import pairwise

import numpy as np
import pytest

from robot_server.anchoring import Anchoring, keep_of_received, min_jerk_rest
from robot_server.brain import BrainConfig
from shared.features import renormalize


def _poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth pose stream (n, 18): unit limb vectors turning slowly."""
    t = np.arange(n)[:, None] / 30.0
    base, speed = rng.normal(size=18), rng.normal(size=18)
    return renormalize(base + np.sin(0.8 * t * speed))


def test_a_received_pose_is_the_command_and_goes_into_the_decoders_context():
    anchoring = Anchoring(BrainConfig(fresh_pose="received"), 30.0)
    anchored: list[np.ndarray] = []
    poses = _poses(5, np.random.default_rng(0))
    for pose in poses:
        command = anchoring.command(np.tile([0.0, -1.0, 0.0], 6), 2.0 * pose, True, anchored.append)
        np.testing.assert_allclose(command, pose, atol=1e-12)  # the received pose, unit limb vectors again
    np.testing.assert_allclose(np.array(anchored), poses, atol=1e-12)


def test_a_gap_is_filled_and_the_command_glides_back_onto_the_received_pose():
    anchoring = Anchoring(BrainConfig(fresh_pose="received"), 30.0)
    poses = _poses(60, np.random.default_rng(1))
    predicted = np.tile([0.0, -1.0, 0.0], 6)  # a decoder far from the operator: the fill must not be it
    commands = []
    for k, pose in enumerate(poses):
        commands.append(anchoring.command(predicted, None if 30 <= k < 33 else pose, True, lambda _: None))
    gap_error = [np.abs(commands[k] - poses[k]).max() for k in range(30, 33)]
    assert max(gap_error) < 0.5 * np.abs(predicted - poses[30]).max()  # filled from the received poses
    after = [float(np.linalg.norm(commands[k] - poses[k])) for k in range(33, 40)]
    assert 0.0 < after[0] and all(b < a for a, b in pairwise(after))  # the glide: no jump, the offset shrinks
    assert after[-1] < 1e-3 * max(after[0], 1e-12) + 1e-9


def test_at_60_hz_the_tick_between_two_frames_holds_the_command_and_counts_as_no_loss():
    anchoring = Anchoring(BrainConfig(), 60.0)
    poses = _poses(20, np.random.default_rng(2))
    for k in range(10):
        command = anchoring.command(poses[k], poses[k], True, lambda _: None)
        delivered = anchoring.delivered
        held = anchoring.command(poses[k], None, True, lambda _: None)  # the tick between two frames
        np.testing.assert_array_equal(held, command)
        assert anchoring.delivered == delivered  # neither delivered nor lost
    assert anchoring.between_frames(1) and not anchoring.between_frames(2)
    assert [anchoring.gap_periods(n) for n in range(5)] == [0, 0, 1, 1, 2]


def test_a_long_loss_hands_the_command_to_the_decoder_without_a_jump():
    anchoring = Anchoring(BrainConfig(), 30.0)
    poses = _poses(10, np.random.default_rng(3))
    for pose in poses:
        last = anchoring.command(pose, pose, True, lambda _: None)
    predicted = renormalize(poses[-1] + 0.5)  # the decoder's own motion, somewhere else
    first = anchoring.command(predicted, None, False, lambda _: None)  # past hold_s: no fill
    assert anchoring.handed_over
    np.testing.assert_allclose(first, last, atol=0.1)  # it starts from the last command ...
    away = [float(np.linalg.norm(anchoring.command(predicted, None, False, lambda _: None) - predicted))
            for _ in range(60)]  # 2 s, five of recall_smoothing_s
    assert all(b < a for a, b in pairwise(away)) and away[-1] < 0.01 * away[0]  # ... and glides to the decoder's


def test_a_glide_keeps_its_share_of_the_offset_from_the_received_pose_counting_what_the_filter_keeps():
    """reanchor_keep_of "received": a filtered estimate that already leans a share a of the way from the received
    pose towards the fill's pose leaves the glide max(k - a, 0) / (1 - a) of its own offset, so the command keeps k
    of the fill's offset from the received pose in all (what is off the line between them counts nothing)."""
    rng = np.random.default_rng(0)
    k = 0.27
    for lean in (0.0, 0.1, 0.2, 0.26, 0.3, 0.8):
        received, start = rng.normal(size=18), rng.normal(size=18)
        span = start - received
        side = rng.normal(size=18)
        side -= side @ span / (span @ span) * span
        estimate = received + lean * span + 0.3 * side
        share = keep_of_received(k, start, estimate, received)
        command = estimate + share * (start - estimate)
        kept = (command - received) @ span / (span @ span)
        assert kept == pytest.approx(max(k, lean), abs=1e-9), (lean, share)
        assert 0.0 <= share <= k
    received = rng.normal(size=18)
    assert keep_of_received(k, received, received, received) == pytest.approx(k)  # no offset: nothing to count


def test_the_minimum_jerk_glide_leaves_less_of_the_offset_each_tick_and_none_at_its_end():
    rest = [min_jerk_rest(k, 3.0) for k in range(7)]
    assert rest[0] == 1.0 and rest[4:] == [0.0, 0.0, 0.0]
    assert all(a > b for a, b in pairwise(rest[:5]))
    np.testing.assert_allclose(rest[2], 0.5)  # symmetric: half way at the middle of the ramp
    np.testing.assert_allclose(rest[1] + rest[3], 1.0)
