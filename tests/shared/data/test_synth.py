import numpy as np
import pytest

from shared.data.corpus import load_corpus, save_corpus
from shared.data.scenarios import expression_set, identity_set
from shared.data.synth_faces import EXPRESSION_INDEX, EXPRESSIONS, FaceSynth, Identity
from shared.data.synth_gestures import STYLES, GestureSynth, Segment, Subject, gesture_corpus
from shared.face_features import face_features
from shared.features import limb_vectors


def test_at_least_twelve_styles_with_the_named_ones():
    assert len(STYLES) >= 12
    for s in ("wave_right", "wave_left", "wave_both", "beat", "circle", "box", "ball", "zigzag", "point", "present",
              "shrug", "rest", "typing"):
        assert s in STYLES


def test_corpus_is_deterministic_and_labelled():
    a, b = gesture_corpus(seed=3, n_clips=3), gesture_corpus(seed=3, n_clips=3)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.joints, y.joints)
        np.testing.assert_array_equal(x.labels, y.labels)
    assert not np.allclose(a[0].joints[:100], gesture_corpus(seed=4, n_clips=1)[0].joints[:100])
    seen = {STYLES[i] for c in gesture_corpus(seed=0, n_clips=6) for i in np.unique(c.labels)}
    assert seen == set(STYLES)


def test_styles_differ_in_motion():
    rng = np.random.default_rng(0)
    synth = GestureSynth()
    feats = {s: limb_vectors(synth.clip([Segment(s, 4.0)], Subject(), rng, noisy=False).joints) for s in STYLES}
    # mean pose or motion energy tells every pair of styles apart
    for i, s in enumerate(STYLES):
        for t in STYLES[i + 1:]:
            pose = np.linalg.norm(feats[s].mean(0) - feats[t].mean(0))
            energy = abs(np.abs(np.diff(feats[s], axis=0)).mean() - np.abs(np.diff(feats[t], axis=0)).mean())
            assert pose > 0.15 or energy > 0.005, (s, t, pose, energy)


def test_wave_right_raises_the_right_hand_and_left_handers_mirror():
    rng = np.random.default_rng(0)
    clip = GestureSynth().clip([Segment("wave_right", 4.0)], Subject(), rng)
    assert clip.summary()["hand_above_shoulder_frac"] > 0.8
    beat_r = GestureSynth().clip([Segment("beat", 4.0)], Subject(right_handed=True), rng, noisy=False).features()
    beat_l = GestureSynth().clip([Segment("beat", 4.0)], Subject(right_handed=False), rng, noisy=False).features()
    # the right-hander moves the right forearm more, the left-hander the left one
    assert np.abs(np.diff(beat_r[:, 12:15], axis=0)).mean() > np.abs(np.diff(beat_r[:, 3:6], axis=0)).mean()
    assert np.abs(np.diff(beat_l[:, 3:6], axis=0)).mean() > np.abs(np.diff(beat_l[:, 12:15], axis=0)).mean()


def test_transitions_are_smooth():
    clip = GestureSynth().clip([Segment("wave_right", 3.0), Segment("box", 3.0)], Subject(), np.random.default_rng(0),
                               noisy=False)
    f = clip.features()
    steps = np.abs(np.diff(f, axis=0)).max(axis=1)
    assert steps.max() < 0.35  # no jump at the boundary (frame 90)


def test_faces_identity_and_expression_are_visible_in_features():
    rng = np.random.default_rng(0)
    a, b = Identity.sample(rng), Identity.sample(rng)
    synth = FaceSynth()
    neutral = np.zeros(300, dtype=int)
    fa = face_features(synth.stream(a, neutral, rng).landmarks)
    fa2 = face_features(synth.stream(a, neutral, rng).landmarks)
    fb = face_features(synth.stream(b, neutral, rng).landmarks)
    happy = face_features(synth.stream(a, np.full(300, EXPRESSION_INDEX["happy"]), rng).landmarks)
    same = np.linalg.norm(fa.mean(0) - fa2.mean(0))
    assert np.linalg.norm(fa.mean(0) - fb.mean(0)) > 3 * same
    assert np.linalg.norm(fa[60:-60].mean(0) - happy[60:-60].mean(0)) > 3 * same
    assert len(EXPRESSIONS) == 7


def test_identity_and_expression_sets_structure():
    ids = identity_set(seed=1, n=2, part_s=(4.0, 5.0))
    assert len(ids) == 2
    for s in ids:
        assert sorted(np.unique(s.audience_id)) == [0, 1, 2]
        assert (s.expr_operator == 0).all() and (s.expr_audience == 0).all()
        styles = [np.bincount(s.gesture.labels[s.part == p]).argmax() for p in range(3)]
        assert len(set(styles)) == 3
        assert s.face_operator.shape == s.face_audience.shape == (s.gesture.frames, 68, 2)
    ex = expression_set(seed=1, n=2, part_s=(4.0, 5.0))
    for s in ex:
        assert (s.audience_id == 0).all()
        by_part = [(s.expr_operator[s.part == p][0], s.expr_audience[s.part == p][0]) for p in range(4)]
        assert by_part[0] == (0, 0) and by_part[1][0] > 0 and by_part[1][1] == 0
        assert by_part[2][0] == 0 and by_part[2][1] > 0 and by_part[3][0] > 0 and by_part[3][1] > 0


@pytest.mark.parametrize("make", [identity_set, expression_set])
def test_another_session_is_the_same_situation_with_new_motion(make):
    """Session 1 of every scene (not only the first) has session 0's plan: its styles, people and expressions part by
    part; its motion and faces are drawn anew. Before, every scene after the first was another plan."""
    first, again = make(seed=3, n=3, part_s=(3.0, 4.0)), make(seed=3, n=3, part_s=(3.0, 4.0), session=1)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.part, b.part)
        np.testing.assert_array_equal(a.gesture.labels, b.gesture.labels)
        np.testing.assert_array_equal(a.audience_id, b.audience_id)
        np.testing.assert_array_equal(a.expr_operator, b.expr_operator)
        np.testing.assert_array_equal(a.expr_audience, b.expr_audience)
        assert b.name == f"{a.name}_s1"
        assert not np.allclose(a.gesture.joints, b.gesture.joints)
        assert not np.allclose(a.face_operator, b.face_operator)
    assert first[1].face_audience.shape == make(seed=3, n=3, part_s=(3.0, 4.0))[1].face_audience.shape
    np.testing.assert_array_equal(first[2].face_audience, make(seed=3, n=3, part_s=(3.0, 4.0))[2].face_audience)


def test_corpus_round_trip(tmp_path):
    scenes = identity_set(seed=2, n=2, part_s=(3.0, 4.0))
    corpus = load_corpus(save_corpus(tmp_path / "c.npz", [], scenes))
    assert len(corpus.scenes) == 2
    np.testing.assert_allclose(corpus.scenes[1].face_audience, scenes[1].face_audience)
    np.testing.assert_allclose(corpus.clips[0].joints, scenes[0].gesture.joints, atol=1e-6)
    np.testing.assert_array_equal(corpus.clips[0].labels, scenes[0].gesture.labels)
