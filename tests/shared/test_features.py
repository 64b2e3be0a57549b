import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.data.synth_gestures import GestureSynth, Segment, Subject
from shared.features import (
    ArmGeometry,
    Standardizer,
    arm_points,
    limb_vectors,
    mirror,
    mirror_joints,
    renormalize,
    to_torso_frame,
)
from shared.skeleton import ARM_CHAINS


def _clip(style="wave_right", seed=0):
    return GestureSynth().clip([Segment(style, 2.0)], Subject(), np.random.default_rng(seed), noisy=False)


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@settings(max_examples=40, deadline=None)
@given(axis=st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda a: np.linalg.norm(a) > 0.1),
       angle=st.floats(-np.pi, np.pi), shift=st.tuples(*[st.floats(-5, 5)] * 3))
def test_features_invariant_to_global_rotation_and_translation(axis, angle, shift):
    joints = _clip().joints
    moved = joints @ _rotation(axis, angle).T + np.asarray(shift)
    np.testing.assert_allclose(limb_vectors(moved), limb_vectors(joints), atol=1e-9)


def test_features_are_unit_vectors():
    f = limb_vectors(_clip().joints).reshape(-1, 6, 3)
    np.testing.assert_allclose(np.linalg.norm(f, axis=-1), 1.0, atol=1e-12)


def test_torso_frame_axes_point_right_up_forward():
    local = to_torso_frame(_clip("point").joints)
    from shared.skeleton import INDEX

    assert (local[:, INDEX["ShoulderRight"], 0] > 0).all()
    assert (local[:, INDEX["Head"], 1] > 0).all()
    assert (local[:, INDEX["FootLeft"], 2] > local[:, INDEX["AnkleLeft"], 2]).all()  # toes point forward


def test_mirror_twice_is_identity_and_swaps_arms():
    f = limb_vectors(_clip().joints)
    np.testing.assert_allclose(mirror(mirror(f)), f)
    m = mirror(f)
    np.testing.assert_allclose(m[:, :9].reshape(-1, 3, 3)[..., 0], -f[:, 9:].reshape(-1, 3, 3)[..., 0])
    np.testing.assert_allclose(m[:, :9].reshape(-1, 3, 3)[..., 1:], f[:, 9:].reshape(-1, 3, 3)[..., 1:])


def test_mirror_of_features_equals_features_of_mirrored_skeleton():
    joints = _clip("wave_right").joints
    mirrored = mirror_joints(to_torso_frame(joints))  # torso-frame coordinates, mirrored
    vecs = [mirrored[:, b] - mirrored[:, a] for chain in ARM_CHAINS for a, b in itertools.pairwise(chain)]
    direct = np.stack([v / np.linalg.norm(v, axis=-1, keepdims=True) for v in vecs], axis=1).reshape(-1, 18)
    np.testing.assert_allclose(direct, mirror(limb_vectors(joints)), atol=1e-9)


def test_inverse_round_trip():
    joints = _clip("circle").joints
    geometry = ArmGeometry.from_joints(joints)
    local = to_torso_frame(joints)
    pts = arm_points(limb_vectors(joints), geometry)  # (T, arm, 4, 3)
    for arm, chain in enumerate(ARM_CHAINS):
        np.testing.assert_allclose(pts[:, arm], local[:, list(chain)], atol=2e-3)


def test_standardizer_round_trip_and_stats():
    x = np.random.default_rng(0).normal(3.0, 2.0, (500, 18))
    s = Standardizer.fit(x)
    z = s.apply(x)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(z.std(axis=0), 1.0, atol=1e-9)
    np.testing.assert_allclose(s.invert(z), x)
    assert Standardizer.from_dict(s.to_dict()).apply(x[:1]).tolist() == z[:1].tolist()


def test_renormalize_projects_onto_unit_sphere():
    x = np.random.default_rng(1).normal(size=(10, 18))
    np.testing.assert_allclose(np.linalg.norm(renormalize(x).reshape(10, 6, 3), axis=-1), 1.0)
