import numpy as np
import pytest

from robot_server.brain import BrainConfig, DecoderClock
from robot_server.relaxation import ARMS, Relaxation, blend_arms
from shared.boundary import DEFAULT_BOUNDARY
from shared.data.synth_gestures import rest_pose
from shared.features import DEFAULT_GEOMETRY, arm_points, renormalize
from shared.models.bundle import Models


@pytest.fixture(scope="module")
def relaxation():
    dec = Models.load().decoder
    return lambda: Relaxation(dec, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, BrainConfig(), 30.0,
                              dec.init_state(dec.pose_std.apply(rest_pose())), DecoderClock(30.0))


def _outside(box, pose):
    """Per arm, whether a point of it is outside `box`."""
    return box.outside(arm_points(pose, DEFAULT_GEOMETRY)[:, 1:]).any(axis=(1, 2))


def test_an_arm_near_the_boundary_goes_to_its_nearest_pose_inside_and_the_other_keeps_its_own(relaxation):
    relax = relaxation()
    pose = rest_pose().copy()
    ahead = np.array([0.1, -0.2, 1.0])
    pose[ARMS[0]] = np.tile(ahead / np.linalg.norm(ahead), 3)  # the left arm ahead, past the boundary's front
    assert list(_outside(relax.box, pose)) == [True, False]
    near = relax.nearest(pose)
    assert not _outside(relax.box, near).any()  # inside by the relaxation's margin
    np.testing.assert_array_equal(near[ARMS[1]], pose[ARMS[1]])
    assert relax.starts[0] is not None and relax.starts[1] is None  # the next tick's solve starts from this one


def test_each_arm_blends_on_its_own_sphere():
    pose, free = rest_pose(), renormalize(rest_pose() + np.tile([0.0, 0.0, 1.0], 6))
    out = blend_arms(pose, free, np.array([1.0, 0.0]))
    np.testing.assert_allclose(out[ARMS[0]], free[ARMS[0]])
    np.testing.assert_allclose(out[ARMS[1]], pose[ARMS[1]])
    np.testing.assert_allclose(np.linalg.norm(out.reshape(6, 3), axis=1), 1.0)


def test_the_relaxed_command_keeps_the_arms_inside_and_returns_no_faster_than_relax_return_s(relaxation):
    relax = relaxation()
    relax.weight[:] = 0.0  # the search's motion had the command
    searched = rest_pose()
    step = 1.0 / (30.0 * relax.cfg.relax_return_s)
    for k in range(40):
        out = relax(searched, np.zeros(relax.dec.config.n_style), 0.1, lambda s, z, tau: z)
        assert not _outside(DEFAULT_BOUNDARY, out).any()
        assert np.all(relax.weight <= min(1.0, (k + 1) * step) + 1e-9)
