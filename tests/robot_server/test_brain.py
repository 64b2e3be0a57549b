import numpy as np
import pytest

from robot_server.brain import Brain, BrainConfig, StyleInput, rest_pose, rest_style
from shared.associator import Associator, AssociatorConfig
from shared.boundary import DEFAULT_BOUNDARY, UNBOUNDED
from shared.data.playback import Playback
from shared.errors import ConfigError
from shared.face_features import face_features
from shared.features import arm_points, renormalize
from shared.metrics import collision_points
from shared.models.bundle import Models
from shared.search import count_outside


@pytest.fixture(scope="module")
def setup():
    m = Models.load()
    pb = Playback.build("identity", seed=3, sequences=1, part_s=(4.0, 5.0))
    z_g = m.gesture_encoder.encode_sequence(pb.features)
    z_f = m.face_encoder.encode_sequence(face_features(pb.face_operator))
    z_a = m.face_encoder.encode_sequence(face_features(pb.face_audience))
    return m, pb, z_g, z_f, z_a


def _brain(m, **cfg):
    a = Associator(AssociatorConfig(sizes=(m.face_encoder.style_size,) * 2 + (m.gesture_encoder.style_size,)))
    return Brain(m.decoder, a, DEFAULT_BOUNDARY, rest_style(m.gesture_encoder), cfg=BrainConfig(**cfg))


def test_sources_follow_the_watchdog(setup):
    m, _, z_g, z_f, z_a = setup
    brain = _brain(m, hold_s=1.0, rest_s=3.0)
    sources = []
    assert brain.step(None, z_a[0]).source == "rest"  # nothing received yet
    for t in range(90):
        sources.append(brain.step(StyleInput(z_g[t], z_f[t]), z_a[t]).source)
    assert set(sources) == {"fresh"} and brain.counters.learned == 90
    gap = [brain.step(None, z_a[90 + k]).source for k in range(150)]
    assert gap[:30] == ["last"] * 30  # up to hold_s
    assert set(gap[30:90]) == {"recalled"}  # up to rest_s
    assert set(gap[90:]) == {"rest"}
    out = brain.step(StyleInput(z_g[240], z_f[240]), z_a[240])
    assert out.source == "fresh" and out.rest_weight < 1.0  # resumes at once, leaves the rest pose smoothly
    assert sum(brain.counters.ticks.values()) == 1 + 90 + 150 + 1


def test_a_style_made_with_an_arm_out_of_view_moves_the_robot_but_is_not_learned(setup):
    m, _, z_g, z_f, z_a = setup
    brain, seen = _brain(m), _brain(m)
    outs = [brain.step(StyleInput(z_g[t], z_f[t], arms_unseen=t >= 30), z_a[t]) for t in range(60)]
    same = [seen.step(StyleInput(z_g[t], z_f[t]), z_a[t]) for t in range(60)]
    assert {o.source for o in outs} == {"fresh"}
    np.testing.assert_array_equal([o.pose for o in outs], [o.pose for o in same])  # the robot moves by it alike
    assert seen.counters.learned == 60 and seen.counters.not_learned_arms_unseen == 0
    assert brain.counters.learned == 30 and brain.counters.not_learned_arms_unseen == 30
    assert brain.associator.created == brain.associator.n and brain.associator.n <= 30


def test_both_arms_out_of_view_recall_their_gesture_once_there_is_something_to_recall(setup):
    m, _, z_g, z_f, z_a = setup
    away = StyleInput(z_g[0], z_f[0], arms_unseen=True, arms_away=True)
    fresh = _brain(m)  # nothing learned: the frame's own style (its arms at rest), as before
    assert fresh.step(away, z_a[0]).source == "fresh" and fresh.counters.recalled_arms_away == 0
    brain, resting = _brain(m), _brain(m, recall_arms_away=False)
    for b in (brain, resting):
        for t in range(150):
            b.step(StyleInput(z_g[t], z_f[t]), z_a[t])
    learned = brain.counters.learned
    outs = [brain.step(StyleInput(z_g[t], z_f[t], arms_unseen=True, arms_away=True), z_a[t]) for t in range(150, 180)]
    assert {o.source for o in outs} == {"recalled"} and brain.counters.recalled_arms_away == 30
    assert brain.counters.learned == learned  # nothing learned from a recall
    recalled = brain._recall(z_a[179])
    assert recalled is not None  # the decoded style went to the recalled one, away from the frame's own
    assert np.linalg.norm(outs[-1].style - recalled) < 0.5 * np.linalg.norm(outs[-1].style - z_g[179])
    off = resting.step(StyleInput(z_g[150], z_f[150], arms_unseen=True, arms_away=True), z_a[150])
    assert off.source == "fresh" and resting.counters.recalled_arms_away == 0
    one_arm = brain.step(StyleInput(z_g[180], z_f[180], arms_unseen=True), z_a[180])  # an arm back in view
    assert one_arm.source == "fresh"


@pytest.mark.parametrize("away", [True, False])
def test_a_tick_without_a_frame_goes_on_recalling_while_the_gesture_is_recalled(setup, away):
    """A 25 fps camera and the robot's 30 Hz: every sixth tick has no frame. While the frames' gesture is recalled
    (both arms out of view, or decoupled) such a tick recalls too, instead of the last fresh style (or the rest pose,
    in a session that never had one)."""
    m, _, z_g, z_f, z_a = setup
    learned, never = _brain(m), _brain(m)
    for t in range(150):
        learned.step(StyleInput(z_g[t], z_f[t]), z_a[t])
    never.associator = learned.associator  # what an earlier session learned, restored
    for brain in (learned, never):
        sources = []
        for t in range(150, 210):
            frame = (StyleInput(z_g[t], z_f[t], arms_unseen=True, arms_away=True) if away
                     else StyleInput(None, z_f[t], decoupled=True))
            sources.append(brain.step(None if t % 6 == 5 else frame, z_a[t]).source)
        assert set(sources) == {"recalled"}, sources


def test_a_frame_without_a_face_is_not_learned_and_recall_goes_by_the_audience(setup):
    m, _, z_g, z_f, z_a = setup
    brain = _brain(m)
    for t in range(60):
        brain.step(StyleInput(z_g[t], z_f[t]), z_a[t])
    nodes = brain.associator.n
    for t in range(60, 90):
        brain.step(StyleInput(z_g[t], None), z_a[t])  # the operator's face not seen: none sent
    assert brain.counters.learned == 60 and brain.counters.not_learned_no_face == 30 and brain.associator.n == nodes
    assert brain.last_face is None  # not the face of a second ago
    out = brain.step(StyleInput(None, None, decoupled=True), z_a[90])
    assert out.source == "recalled"  # from the audience's face alone


def test_decoupled_frames_recall_from_the_faces(setup):
    m, _, z_g, z_f, z_a = setup
    brain = _brain(m)
    for t in range(150):
        brain.step(StyleInput(z_g[t], z_f[t]), z_a[t])
    out = brain.step(StyleInput(None, z_f[150], decoupled=True), z_a[150])
    assert out.source == "recalled"


def test_rest_is_reached_smoothly(setup):
    m, _, z_g, z_f, z_a = setup
    brain = _brain(m, hold_s=0.1, rest_s=0.2, rest_blend_s=1.0)
    live = np.array([brain.step(StyleInput(z_g[t], z_f[t]), z_a[t]).pose for t in range(60)])
    poses = np.array([brain.step(None, None).pose for _ in range(90)])
    # the blend into rest never moves an arm faster than the operator's own motion did (a jump would)
    assert np.abs(np.diff(poses, axis=0)).max() <= np.abs(np.diff(live, axis=0)).max()
    np.testing.assert_allclose(poses[-1], rest_pose(), atol=1e-6)


def test_every_command_is_inside_the_boundary(setup):
    m, _, z_g, z_f, z_a = setup
    brain = _brain(m, search=True)
    rng = np.random.default_rng(0)
    total = 0
    for t in range(len(z_g)):
        frame = StyleInput(z_g[t], z_f[t]) if rng.random() < 0.6 else None
        total += collision_points(brain.step(frame, z_a[t]).pose[None], DEFAULT_BOUNDARY)
    assert total == 0


def test_the_command_never_waits_for_a_replan(setup):
    # a tick leaves the projection's check and the search to `plan`, called once its command is out; the winner
    # (held, as the paper does) drives the following ticks, the next search is decided on the winner's last tick (no
    # tick of the original style in between); the paper's order (search_after_command off) checks and searches
    # inside the tick
    m, _, z_g, z_f, z_a = setup
    deferred = _brain(m, search=True, follow_correction=False)
    in_tick = _brain(m, search=True, search_after_command=False, follow_correction=False)
    checks = []
    collisions = deferred.searcher.collisions
    deferred.searcher.collisions = lambda *a, **k: checks.append(1) or collisions(*a, **k)
    outs = []
    for t in range(len(z_g)):
        out = deferred.tick(StyleInput(z_g[t], z_f[t]), z_a[t])
        assert not out.replanned and out.search is None and not checks  # neither checked nor searched in the tick
        searched = deferred.plan()
        assert len(checks) == 1
        checks.clear()
        outs.append((out, searched))
        if searched is not None:
            break
    else:
        pytest.fail("the clip's projection never left the boundary: no replan to test")
    assert deferred.counters.replans == 1
    winner = searched.style
    gaps = []  # the decoder's style glides towards the winner from the tick after the search on, for 5 ticks
    for t in range(len(outs), len(outs) + 5):
        gaps.append(float(np.linalg.norm(deferred.tick(StyleInput(z_g[t], z_f[t]), z_a[t]).style - winner)))
        deferred.plan()
    assert (np.diff(gaps) <= 1e-9).all()
    total = 0
    for t in range(len(z_g)):
        out = in_tick.step(StyleInput(z_g[t], z_f[t]), z_a[t])
        total += int(out.replanned)
    assert total > 0 and in_tick.counters.replans == total


def test_a_winner_is_kept_as_a_correction_the_operator_moves_under(setup):
    # by default the winner's correction (winner minus the style it replaced) rides on each fresh style, and what
    # the next tick decodes is checked after every command
    m, _, z_g, z_f, z_a = setup
    brain = _brain(m, search=True)
    checked = []
    collisions = brain.searcher.collisions
    def counted(state, style, glide=None):
        checked.append(style)
        return collisions(state, style, glide)

    brain.searcher.collisions = counted
    for t in range(len(z_g)):
        brain.tick(StyleInput(z_g[t], z_f[t]), z_a[t])
        assert not checked  # nothing is checked inside the tick
        searched = brain.plan()
        assert len(checked) == 1
        np.testing.assert_allclose(checked.pop(), z_g[t])  # no correction before the first winner
        if searched is not None:
            break
    else:
        pytest.fail("the clip's projection never left the boundary: no replan to test")
    correction = searched.style - z_g[t]
    alpha = 1.0 - np.exp(-1.0 / (brain.tick_hz * brain.cfg.style_smoothing_s))
    for k in range(t + 1, t + 1 + brain._commit_ticks):  # the committed ticks: fresh style + the same correction
        before = brain._smoothed.copy()
        out = brain.tick(StyleInput(z_g[k], z_f[k]), z_a[k])
        np.testing.assert_allclose(out.style, before + alpha * (z_g[k] + correction - before))
        replanned = brain.plan() is not None
        assert len(checked) == 1  # what the next tick decodes is checked after every command
        np.testing.assert_allclose(checked.pop(), z_g[k] + correction)
        if replanned:
            break  # a new winner, with its own correction from here


def test_the_relaxation_brings_the_searched_command_back_towards_the_unconstrained_motion(setup):
    # each arm of the command moves from the search's pose towards a target as far as its points stay in the
    # boundary: the unconstrained decoder's pose (relax_nearest off; the blend then stops at the boundary) or its
    # nearest pose inside (the default, drawn towards the last command by relax_inertia). Every relaxed command is
    # inside; an arm's blend rises by at most 1 / relax_return_s a second; each is nearer the unconstrained motion
    # than the search's alone, the nearest pose without inertia nearer than the blend; where the unconstrained pose
    # is clear of the margin, it is the command
    m, _, z_g, z_f, z_a = setup
    free, searched = _brain(m, search=False), _brain(m, search=True, relax=False)
    relaxed = {"blend": _brain(m, search=True, relax_nearest=False), "nearest": _brain(m, search=True),
               "nearest_now": _brain(m, search=True, relax_inertia=0.0)}
    blend = relaxed["blend"]
    step = 1.0 / (blend.tick_hz * blend.cfg.relax_return_s)
    d = dict.fromkeys(("searched", *relaxed), 0.0)
    weights, blended, followed = [], 0, 0
    for t in range(len(z_g)):
        frame = StyleInput(z_g[t], z_f[t])
        target = free.step(frame, z_a[t]).pre_clamp
        before = blend.relaxation.weight.copy()
        out = {"searched": searched.step(frame, z_a[t]).pre_clamp}
        for name, brain in relaxed.items():
            out[name] = brain.step(frame, z_a[t]).pre_clamp
            assert count_outside(out[name][None, None], DEFAULT_BOUNDARY, brain.geometry)[0] == 0
        assert np.all(blend.relaxation.weight <= before + step + 1e-9)
        weights.append(blend.relaxation.weight.copy())
        blended += int(np.any(blend.relaxation.weight < 1.0))
        nearest = relaxed["nearest"]
        clear = not nearest.relaxation.box.outside(arm_points(target, nearest.geometry)[:, 1:]).any()
        if clear and nearest.rest_weight == 0.0:  # (the first ticks blend out of the rest pose)
            np.testing.assert_allclose(out["nearest"], target, atol=1e-12)
            followed += 1
        for name in d:
            d[name] += float(np.sum((out[name] - target) ** 2))
    assert blend.counters.replans > 0 and blended > 0  # the clip leaves the boundary: the search and the blend ran
    assert 0 < followed < len(z_g)
    assert np.all((np.asarray(weights) >= 0) & (np.asarray(weights) <= 1))
    assert d["nearest_now"] < d["blend"] < 0.8 * d["searched"]
    assert d["nearest"] < 0.8 * d["searched"]


def test_hostile_style_values_do_not_break_the_brain(setup):
    m, _, z_g, z_f, z_a = setup
    brain = _brain(m)
    out = brain.step(StyleInput(np.full(z_g.shape[1], 1e3), z_f[0]), z_a[0])
    assert np.isfinite(out.pose).all()


def test_the_pipeline_owns_rate_and_seed(setup):
    """The watchdog counts seconds at any rate, and the search draws from the pipeline's seed."""
    from robot_server.pipeline import Pipeline, PipelineConfig

    m, _, z_g, z_f, z_a = setup
    for hz in (30.0, 60.0):
        pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z_g.shape[1]))),
                        PipelineConfig(tick_hz=hz, brain=BrainConfig(hold_s=0.5, rest_s=1.0, learn=False)))
        pipe.step(StyleInput(z_g[0], z_f[0]), z_a[0])
        sources = [pipe.step(None).brain.source for _ in range(int(2 * hz))]
        assert sources.index("rest") == int(1.0 * hz)  # nothing to recall from: the last style until rest_s
        assert pipe.brain.searcher.cfg == PipelineConfig().search.within(1e3 / hz)  # a replan fits in a tick
    draws = [Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z_g.shape[1]))),
                      PipelineConfig(seed=s)).brain.rng.random() for s in (1, 1, 2)]
    assert draws[0] == draws[1] != draws[2]


@pytest.mark.parametrize(("gap_fill", "profile", "gp_ells"), [
    ("predictors", "min_jerk", ()), ("predictors", "exponential", ()), ("continuation", "min_jerk", ()),
    ("predictors", "min_jerk", (3.0, 4.0, 6.0, 8.0))])
def test_anchored_decoding_follows_and_reanchors_without_a_jump(setup, gap_fill, profile, gp_ells):
    """Anchored: fresh ticks follow the received pose; after a 20-frame gap the command glides back, no step larger
    than the truth's largest frame-to-frame step (the gap filled by the predictors' blend, with the Gaussian-process
    predictors or without, or by the decoder; the glide a minimum-jerk ramp, which ends within reanchor_s, or an
    exponential approach)."""
    from dataclasses import replace

    from robot_server.pipeline import Pipeline, PipelineConfig
    from shared.data.synth_gestures import GestureSynth, Segment, Subject

    m = setup[0]
    if m.anchored is None:
        pytest.skip("no anchored decoder ships beside the default pair")
    rng = np.random.default_rng(2)
    feats = GestureSynth().clip([Segment("wave_right", 6.0)], Subject(), rng, noisy=False).features()
    z = m.gesture_encoder.encode_sequence(feats)
    assoc = Associator(AssociatorConfig(sizes=(16, 16, z.shape[1])))
    cfg = PipelineConfig.offline(mode="anchored")
    brain_cfg = replace(cfg.brain, gap_fill=gap_fill, reanchor_profile=profile, gap_gp_ells=gp_ells)
    pipe = Pipeline(m, assoc, replace(cfg, brain=brain_cfg), boundary=UNBOUNDED)
    pipe.start(feats[:5], z[4])
    gap = range(90, 110)
    out, offset = [], []
    for t in range(5, 150):
        out.append(pipe.step(None if t in gap else StyleInput(z[t], None, pose=feats[t])).brain.pose)
        offset.append(float(np.abs(pipe.brain.anchoring.offset).max()))  # what the next tick's command carries
    out = np.array(out)
    ramp = round(brain_cfg.reanchor_s * cfg.tick_hz)  # the glide's ticks
    assert offset[110 - 5] > 0.0  # the command glides ...
    if profile == "min_jerk":  # ... for `ramp` ticks from the return (t = 110 ... 112), then is on the received poses
        assert offset[110 - 5 + ramp - 2] > 0.0 and max(offset[110 - 5 + ramp - 1 :]) == 0.0
    truth = feats[5:150]
    # fresh ticks follow the received pose (the predictors' blend of estimates, on a clean tracker, within 0.01)
    np.testing.assert_allclose(out[:80], truth[:80], atol=1e-6 if gap_fill == "continuation" else 0.01)
    step = np.linalg.norm(np.diff(out, axis=0), axis=1)
    truth_step = np.linalg.norm(np.diff(truth, axis=0), axis=1).max()
    assert step[80:130].max() <= truth_step, (step[80:130].max(), truth_step)
    np.testing.assert_allclose(out[-1], truth[-1], atol=0.02)  # re-anchored


def test_a_short_gap_ends_in_a_geometric_glide_that_keeps_the_return_smooth(setup):
    """Anchored, a gap shorter than reanchor_gap_frames: with reanchor_keep k the command on the returning tick keeps
    k of the fill's offset from the received pose and k of what is left each tick after, so it is back on the
    received poses within a few ticks; the third difference (jerk) around the return is smaller than when the
    command jumps onto the received pose at once (k = 0, which leaves no offset)."""
    from dataclasses import replace

    from robot_server.pipeline import Pipeline, PipelineConfig

    m, feats, z = _anchored_wave(setup, 5.0, 4)
    gap = range(60, 64)
    shipped = BrainConfig().reanchor_keep
    assert 0.0 < shipped < 1.0
    runs = {}
    for keep in (0.0, shipped):
        cfg = PipelineConfig.offline(mode="anchored")
        cfg = replace(cfg, brain=replace(cfg.brain, reanchor_keep=keep))
        pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z.shape[1]))), cfg, boundary=UNBOUNDED)
        pipe.start(feats[:5], z[4])
        out, offset = [], []
        for t in range(5, 90):
            out.append(pipe.step(None if t in gap else StyleInput(z[t], None, pose=feats[t])).brain.pose)
            offset.append(pipe.brain.anchoring.offset.copy())
        runs[keep] = (np.array(out), np.array(offset))
    ret = 64 - 5  # the returning tick's index
    assert np.abs(runs[0.0][1]).max() == 0.0  # no glide: the received pose at once
    out, offset = runs[shipped]
    assert np.abs(offset[ret - 1]).max() == 0.0 and np.abs(offset[ret]).max() > 1e-4  # the glide starts on return
    for k in range(ret, ret + 6):  # ... and what is left shrinks by k each tick
        np.testing.assert_allclose(offset[k + 1], shipped * offset[k], rtol=1e-9, atol=1e-15)
    jerk = {keep: np.abs(np.diff(o[ret - 6 : ret + 8], n=3, axis=0)).sum() for keep, (o, _) in runs.items()}
    assert jerk[shipped] < 0.8 * jerk[0.0], jerk
    np.testing.assert_allclose(out[ret + 12 :], runs[0.0][0][ret + 12 :], atol=1e-3)  # back on the received poses


def test_on_a_lossy_link_a_short_gaps_glide_keeps_the_lossy_share_and_on_a_good_one_the_usual(setup):
    """reanchor_keep_lossy: while the link delivers at most the band's low share of the frames (here 1 in 6), a short
    gap's glide keeps reanchor_keep_lossy of the offset each tick; once every frame arrives again for a window, it
    keeps reanchor_keep; in between the two blend."""
    from dataclasses import replace

    from robot_server.pipeline import Pipeline, PipelineConfig

    m, feats, z = _anchored_wave(setup, 14.0, 4)
    cfg = PipelineConfig.offline(mode="anchored")
    cfg = replace(cfg, brain=replace(cfg.brain, reanchor_keep_lossy=0.6))
    assert cfg.brain.reanchor_keep == pytest.approx(0.27) and cfg.brain.reanchor_lossy_band == (0.2, 0.3)
    pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z.shape[1]))), cfg, boundary=UNBOUNDED)
    pipe.start(feats[:5], z[4])
    offsets, keeps = [], []
    for t in range(5, 245):  # 8 s at 1 frame in 6 (gaps of 5: short); the share starts at 1
        got = t % 6 == 0
        pipe.step(StyleInput(z[t], None, pose=feats[t]) if got else None)
        offsets.append(pipe.brain.anchoring.offset.copy())
        keeps.append(pipe.brain.anchoring.keep())
    assert keeps[0] == pytest.approx(0.27) and keeps[-1] == pytest.approx(0.6)  # trusted until it drops frames
    with pytest.raises(ConfigError, match="reanchor-lossy-band"):
        BrainConfig(reanchor_lossy_band=(0.3, 0.2))
    ret = max(i for i in range(len(offsets) - 1) if (i + 5) % 6 == 0)  # the last returning tick
    assert np.abs(offsets[ret]).max() > 1e-4
    np.testing.assert_allclose(offsets[ret + 1], 0.6 * offsets[ret], rtol=1e-9, atol=1e-15)
    for t in range(245, 365):  # 4 s with every frame
        pipe.step(StyleInput(z[t], None, pose=feats[t]))
    assert pipe.brain.anchoring.keep() == pytest.approx(0.27)
    pipe.brain.anchoring.delivered = 0.25  # halfway across the band
    assert pipe.brain.anchoring.keep() == pytest.approx(0.5 * (0.6 + 0.27))


def test_on_a_noisy_sensor_the_returning_command_counts_what_the_filtered_pose_keeps(setup):
    """Anchored, a short gap on a noisy sensor: the filtered pose on the returning tick already leans towards the
    fill, so with reanchor_keep_of "received" the command there is nearer the received pose than with "filtered"
    (which keeps k of the filtered pose's offset on top); on a clean sensor the filter leans next to nothing and
    the two are the same within a fraction of the offset."""
    from dataclasses import replace

    from robot_server.pipeline import Pipeline, PipelineConfig

    m, clean, _ = _anchored_wave(setup, 6.0, 5)
    noisy = renormalize(clean + np.random.default_rng(1).normal(scale=0.05, size=clean.shape))
    gaps = [range(40 + 15 * i, 43 + 15 * i) for i in range(8)]  # 3-frame gaps, then 12 received
    returns = [g.stop for g in gaps]
    near = {}
    for name, feats in (("noisy", noisy), ("clean", clean)):
        zs = m.gesture_encoder.encode_sequence(feats)
        for of in ("received", "filtered"):
            cfg = PipelineConfig.offline(mode="anchored")
            cfg = replace(cfg, brain=replace(cfg.brain, reanchor_keep_of=of))
            pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, zs.shape[1]))), cfg, boundary=UNBOUNDED)
            pipe.start(feats[:5], zs[4])
            out = {}
            for t in range(5, returns[-1] + 1):
                lost = any(t in g for g in gaps)
                out[t] = pipe.step(None if lost else StyleInput(zs[t], None, pose=feats[t])).brain.pose
            near[name, of] = np.array([np.linalg.norm(out[t] - feats[t]) for t in returns])
    assert near["noisy", "received"].mean() < 0.9 * near["noisy", "filtered"].mean(), near
    assert np.all(near["noisy", "received"] <= near["noisy", "filtered"] + 1e-9)
    np.testing.assert_allclose(near["clean", "received"], near["clean", "filtered"], rtol=0.1, atol=1e-4)


def _anchored_wave(setup, seconds: float, seed: int):
    """The models (skipping without an anchored decoder), a clean synthetic right-hand wave and its styles."""
    from shared.data.synth_gestures import GestureSynth, Segment, Subject

    m = setup[0]
    if m.anchored is None:
        pytest.skip("no anchored decoder ships beside the default pair")
    feats = GestureSynth().clip([Segment("wave_right", seconds)], Subject(), np.random.default_rng(seed),
                                noisy=False).features()
    return m, feats, m.gesture_encoder.encode_sequence(feats)


def test_a_loss_past_hold_s_hands_the_anchored_command_to_the_decoder_and_back_without_a_jump(setup):
    """Anchored: a fill is a guess for a short loss. Past hold_s the decoder's own motion from the last style takes
    the command over (gliding, as a recalled style does), so the fill does not run on for seconds; when frames
    return the command glides back onto them. No step larger than the truth's largest (give or take the 0.01 the
    filtered command follows a clean pose within), before, during or after."""
    from dataclasses import replace

    from robot_server.pipeline import Pipeline, PipelineConfig

    m, feats, z = _anchored_wave(setup, 9.0, 3)
    cfg = PipelineConfig.offline(mode="anchored")
    cfg = replace(cfg, brain=replace(cfg.brain, hold_s=1.0))
    pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z.shape[1]))), cfg, boundary=UNBOUNDED)
    pipe.start(feats[:5], z[4])
    loss = range(100, 190)  # 3 s
    out, handed = [], []
    for t in range(5, 260):
        out.append(pipe.step(None if t in loss else StyleInput(z[t], None, pose=feats[t])).brain.pose)
        handed.append(pipe.brain.anchoring.handed_over)
    out_a, truth = np.array(out), feats[5:260]
    assert not any(handed[: 100 - 5 + 30]) and all(handed[100 - 5 + 31 : 190 - 5])  # handed over after 1 s
    assert not handed[-1]
    step = np.linalg.norm(np.diff(out_a, axis=0), axis=1)
    truth_step = np.linalg.norm(np.diff(truth, axis=0), axis=1).max()
    assert step.max() <= truth_step + 0.01, (int(step.argmax()), step.max(), truth_step)
    assert step[100 - 5 + 31 : 190 - 5].max() < 0.5 * truth_step  # the fill does not run on
    np.testing.assert_allclose(out_a[-1], truth[-1], atol=0.02)  # back on the received poses


def test_the_neck_follows_the_operators_head_within_its_limits_and_rests(setup):
    """The head's yaw and pitch drive the neck at most at the velocity limit and within the joint limits; the
    watchdog holds them through a loss and rests them after rest_s, like the arms; decoupled, the head faces ahead."""
    from robot_server.pipeline import Pipeline, PipelineConfig

    m, _, z_g, z_f, z_a = setup
    cfg = PipelineConfig(brain=BrainConfig(hold_s=0.5, rest_s=1.0, learn=False))
    pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z_g.shape[1]))), cfg)
    step = cfg.max_joint_speed_rad_s / cfg.tick_hz
    neck = [pipe.step(StyleInput(z_g[t], z_f[t], head=(2.0, 0.3)), z_a[t]).q[:2] for t in range(30)]
    neck_a = np.array(neck)
    assert np.abs(np.diff(neck_a, axis=0)).max() <= step + 1e-9  # the velocity limit
    np.testing.assert_allclose(neck_a[-1], [1.2, 0.3])  # yaw at its limit (2.0 asked), pitch where asked
    held = [pipe.step(None).q[:2] for _ in range(10)]  # a loss shorter than hold_s: the head stays
    np.testing.assert_allclose(held[-1], [1.2, 0.3])
    for _ in range(60):  # past rest_s
        rested = pipe.step(None).q[:2]
    np.testing.assert_allclose(rested, [0.0, 0.0], atol=1e-9)
    pipe.step(StyleInput(z_g[40], z_f[40], head=(-0.4, 0.0)), z_a[40])
    for t in range(41, 60):
        q = pipe.step(StyleInput(None, z_f[t], decoupled=True, head=(-0.4, 0.0)), z_a[t]).q
    np.testing.assert_allclose(q[:2], [0.0, 0.0], atol=1e-9)


def test_while_the_arms_gesture_is_recalled_for_an_operator_at_a_desk_the_head_follows_theirs(setup):
    from robot_server.pipeline import Pipeline, PipelineConfig

    m, _, z_g, z_f, z_a = setup
    pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z_g.shape[1]))), PipelineConfig())
    for t in range(150):
        pipe.step(StyleInput(z_g[t], z_f[t]), z_a[t])
    necks = []
    for t in range(150, 200):  # every sixth tick without a frame, as with a 25 fps camera
        frame = StyleInput(z_g[t], z_f[t], head=(0.3, 0.2), arms_unseen=True, arms_away=True)
        out = pipe.step(None if t % 6 == 5 else frame, z_a[t])
        assert out.brain.source == "recalled"
        necks.append(out.q[:2])
    np.testing.assert_allclose(necks[-20:], [[0.3, 0.2]] * 20)  # held through the ticks without a frame too
    # (a decoupled operator's faces ahead: above)


def test_anchored_decoding_of_frames_without_a_pose_decodes_their_style(setup):
    """An operator run with --no-publish-pose sends styles alone: anchored decoding then decodes them, as `style`
    does, instead of treating every frame as lost (its fill stood still on the start pose)."""
    from robot_server.pipeline import Pipeline, PipelineConfig
    from shared.metrics import mse

    m, feats, z = _anchored_wave(setup, 6.0, 2)
    std = m.decoder.pose_std
    errors, moved = {}, {}
    for mode in ("style", "anchored"):
        pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z.shape[1]))),
                        PipelineConfig.offline(mode=mode), boundary=UNBOUNDED)
        pipe.start(feats[:5], z[4])
        out = np.array([pipe.step(StyleInput(z[t], None)).brain.pose for t in range(5, 180)])
        errors[mode] = mse(std.apply(out), std.apply(feats[5:180]))
        moved[mode] = float(np.abs(np.diff(out[-60:], axis=0)).sum())
        if mode == "anchored":
            assert pipe.brain.counters.poseless == 175
    assert errors["anchored"] < 1.5 * errors["style"], errors
    truth_moved = float(np.abs(np.diff(feats[120:180], axis=0)).sum())
    assert moved["anchored"] > 0.2 * truth_moved, (moved, truth_moved)  # it waves: 0.05 of the truth's before


@pytest.mark.parametrize("search_fresh_s", [0.5, 0.0, np.inf])
def test_anchored_decoding_checks_the_projection_after_fresh_ticks_only_on_a_lossy_link(setup, search_fresh_s):
    """A fresh tick of anchored decoding commands the received pose, which the search cannot bend: its projection is
    checked (and searched) only within `search_fresh_s` of the last tick without a received pose, so the decoder's
    continuation is bent before the next gap on a lossy link; after a lost tick, where the continuation is in the
    command, and after a frame without a pose it always is."""
    m, feats, z = _anchored_wave(setup, 4.0, 5)
    a = Associator(AssociatorConfig(sizes=(m.face_encoder.style_size,) * 2 + (m.gesture_encoder.style_size,)))
    brain = Brain(m.anchored, a, DEFAULT_BOUNDARY, rest_style(m.gesture_encoder),
                  cfg=BrainConfig(search=True, search_fresh_s=search_fresh_s), anchored=True)
    checked = []
    collisions = brain.searcher.collisions
    brain.searcher.collisions = lambda *args, **kw: checked.append(1) or collisions(*args, **kw)
    kinds = ["fresh"] * 25 + ["lost"] * 3 + ["fresh"] * 20 + ["poseless"] * 2 + ["fresh"] * 3
    per_tick, expected, posed = [], [], 0
    for t, kind in enumerate(kinds):
        frame = None if kind == "lost" else StyleInput(z[t], None, pose=None if kind == "poseless" else feats[t])
        brain.tick(frame)
        checked.clear()
        brain.plan()
        per_tick.append(len(checked) > 0)
        posed = posed + 1 if kind == "fresh" else 0
        expected.append(kind != "fresh" or posed <= search_fresh_s * brain.tick_hz)
    assert per_tick == expected
    assert any(expected) and (search_fresh_s == np.inf or not all(expected))


def test_a_frame_one_tick_late_does_not_reopen_the_check_after_fresh_ticks_and_a_lost_one_does(setup):
    """`search_fresh_s` counts losses, not lateness: after one tick without a frame, a frame with none of the run's
    frames lost (it came a tick late: jitter, a busy machine) lets the count go on, so the check stays off; one
    after a frame that never arrived, or after two ticks without a frame, checks again for `search_fresh_s`. The
    tick without a frame is checked either way (its fill is in the command)."""
    m, feats, z = _anchored_wave(setup, 4.0, 6)
    a = Associator(AssociatorConfig(sizes=(m.face_encoder.style_size,) * 2 + (m.gesture_encoder.style_size,)))
    brain = Brain(m.anchored, a, DEFAULT_BOUNDARY, rest_style(m.gesture_encoder),
                  cfg=BrainConfig(search=True, search_fresh_s=0.5), anchored=True)
    checked = []
    collisions = brain.searcher.collisions
    brain.searcher.collisions = lambda *args, **kw: checked.append(1) or collisions(*args, **kw)
    # (frame lost before it; None: no frame this tick)
    ticks = [0] * 20 + [None, 0] + [0] * 3 + [None, 1] + [0] * 20 + [None, None, 0] + [0] * 3
    per_tick = []
    for t, lost in enumerate(ticks):
        brain.tick(None if lost is None else StyleInput(z[t], None, pose=feats[t], lost=lost))
        checked.clear()
        brain.plan()
        per_tick.append(len(checked) > 0)
    window = int(0.5 * brain.tick_hz)  # 15 ticks
    assert per_tick[:window] == [True] * window and per_tick[window:20] == [False] * (20 - window)
    assert per_tick[20:25] == [True, False, False, False, False]  # late: checked on its empty tick only
    assert per_tick[25:27] == [True, True] and all(per_tick[27:27 + window - 1])  # a loss: the window again
    assert not any(per_tick[27 + window:47])
    assert per_tick[47:49] == [True, True] and all(per_tick[49:])  # two ticks without a frame: a gap


def test_the_decoder_keeps_its_speed_at_any_tick_rate(setup, monkeypatch):
    """The decoder steps at the 30 Hz it was trained at whatever the tick's rate (`DecoderClock`), each step with the
    newest frame's style: at 20, 25 and 60 Hz its motion at a given time is the 30 Hz one's (measured: 0.3-1.5% of
    the motion's variance, against 26-83% with one step a tick)."""
    import robot_server.brain as brain_module

    m, pb, z_g, _, _ = setup
    dec = m.decoder
    context = dec.pose_std.apply(pb.features[:10])

    def run(hz: float) -> np.ndarray:
        state, clock, poses = dec.init_state(context), brain_module.DecoderClock(hz), []
        for k in range(int(4.0 * hz)):
            z = z_g[max(int(np.floor((k + 1) * 30 / hz - 1 + 1e-9)), 0)]  # the newest frame at tick k's time
            poses.append(clock.tick(lambda: dec.pose_std.invert(dec.step(state, z))))  # noqa: B023 (called now)
        return np.array(poses)

    ref = run(30.0)

    def error(hz: float) -> float:
        p = run(hz)
        t = (np.arange(len(p)) + 1) * 30 / hz - 1  # tick k (from 1) is at k / hz s: the 30 Hz run's tick there
        keep = (t >= 0) & (t <= len(ref) - 2)
        i, w = np.floor(t[keep]).astype(int), (t[keep] % 1)[:, None]
        return float((((1 - w) * ref[i] + w * ref[i + 1] - p[keep]) ** 2).mean() / ref.var(axis=0).mean())

    clocked = {hz: error(hz) for hz in (20.0, 25.0, 60.0)}
    one_step_a_tick = {}
    for hz in clocked:
        monkeypatch.setattr(brain_module, "FRAME_HZ", hz)  # the clock's ratio 1: one step a tick, as before it
        one_step_a_tick[hz] = error(hz)
    assert all(clocked[hz] < 0.05 and one_step_a_tick[hz] > 0.2 for hz in clocked), (clocked, one_step_a_tick)


def test_ticks_faster_than_the_frames_hold_the_command_between_two(setup):
    """Anchored, at 60 Hz with a frame every other tick: the tick between two frames holds the last command, and the
    command's path is the 30 Hz robot's (before, the tick between was a one-tick gap, filled by extrapolating the
    noisy tracked pose: on the demo scenario the path was 3.2 times the 30 Hz one, a tremble)."""
    from dataclasses import replace

    from robot_server.pipeline import Pipeline, PipelineConfig

    m, pb, z_g, z_f, z_a = setup
    if m.anchored is None:
        pytest.skip("no anchored decoder ships beside the default pair")
    noisy = renormalize(pb.features + np.random.default_rng(5).normal(0.0, 0.03, pb.features.shape))  # a tracker's

    def run(hz: float) -> tuple[np.ndarray, list[bool]]:
        cfg = replace(PipelineConfig.offline(mode="anchored"), tick_hz=hz)
        pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z_g.shape[1]))), cfg)
        pipe.start(noisy[:10], z_g[9])
        poses, fresh, taken = [], [], 9
        for k in range(int(3.0 * hz)):
            j = 10 + int(np.floor((k + 1) * 30 / hz - 1 + 1e-9))
            frame = StyleInput(z_g[j], z_f[j], pose=noisy[j]) if j > taken else None
            taken = max(taken, j)
            poses.append(pipe.step(frame, z_a[j]).brain.pose)
            fresh.append(frame is not None)
        return np.array(poses), fresh

    def path(p: np.ndarray) -> float:
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())

    p30, _ = run(30.0)
    p60, fresh = run(60.0)
    between = [k for k in range(1, len(p60)) if not fresh[k]]
    assert len(between) > 80 and all(np.array_equal(p60[k], p60[k - 1]) for k in between)
    assert path(p60) < 1.1 * path(p30), (path(p60), path(p30))


def test_what_the_frames_count_keeps_its_time_at_any_tick_rate(setup):
    """Settings counted in the decoder's frames take as long at 60 Hz as at 30: a winner's commitment, the gap
    predictors' error window and a short gap's glide (before, each counted ticks, half the time at 60 Hz)."""
    from dataclasses import replace

    from robot_server.pipeline import Pipeline, PipelineConfig

    m, pb, z_g, z_f, z_a = setup
    if m.anchored is None:
        pytest.skip("no anchored decoder ships beside the default pair")

    def run(hz: float) -> tuple[Brain, float]:
        cfg = replace(PipelineConfig.offline(mode="anchored"), tick_hz=hz)
        pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z_g.shape[1]))), cfg)
        pipe.start(pb.features[:10], z_g[9])
        per_frame, taken, offsets = int(hz / 30), 9, []
        for k in range(int(2.0 * hz)):
            j = 10 + int(np.floor((k + 1) * 30 / hz - 1 + 1e-9))
            frame = StyleInput(z_g[j], z_f[j], pose=pb.features[j]) if j > taken and j != 40 else None  # 40 lost
            taken = max(taken, j)
            pipe.step(frame, z_a[j])
            offsets.append(float(np.linalg.norm(pipe.brain.anchoring.offset)))
        back = 32 * per_frame - 1  # the tick frame 41 comes on, after the gap
        return pipe.brain, offsets[back + per_frame] / offsets[back]  # what is left a frame period after

    b30, kept30 = run(30.0)
    b60, kept60 = run(60.0)
    assert b60._commit_ticks == 2 * b30._commit_ticks == 2 * b30.cfg.commit_frames
    assert b60.anchoring.gap_fill is not None and b30.anchoring.gap_fill is not None
    # the predictors step once a frame at 60 Hz
    assert b60.anchoring.gap_fill.rate == pytest.approx(b30.anchoring.gap_fill.rate)
    assert kept30 == pytest.approx(b30.anchoring.keep(), rel=1e-6)
    assert kept60 == pytest.approx(b60.anchoring.keep(), rel=1e-6)


def test_the_ticks_between_two_frames_are_counted_apart_from_lost_frames(setup):
    """At 60 Hz with frames at 30, every other tick has no frame and lost none: the summary says how many of its
    "last" ticks were such ticks, so they are not read as lost frames (none at 30 Hz)."""
    from robot_server.status import ticks_line

    m, _, z_g, z_f, z_a = setup
    a = Associator(AssociatorConfig(sizes=(m.face_encoder.style_size,) * 2 + (m.gesture_encoder.style_size,)))
    frames = [1, 0, 1, 0, 0, 0, 1, 0]  # a frame every other tick, and one lost (ticks 4-5: one frame period)
    for hz, between in ((60.0, 4), (30.0, 0)):
        brain = Brain(m.decoder, a, DEFAULT_BOUNDARY, rest_style(m.gesture_encoder), tick_hz=hz)
        for t, fresh in enumerate(frames):
            brain.tick(StyleInput(z_g[t], z_f[t]) if fresh else None, z_a[t])
        assert brain.counters.between_frames == between, hz
    summary = {"ticks": {"fresh": 3, "last": 5, "recalled": 0, "rest": 0}, "ticks_between_frames": 4}
    assert ticks_line(summary) == ("fresh 3 (38%), last 5 (62%; 4 of them between two frames), recalled 0 (0%), "
                                   "rest 0 (0%)")
