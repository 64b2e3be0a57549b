from dataclasses import replace

import numpy as np
import pytest

from shared.boundary import DEFAULT_BOUNDARY
from shared.data.synth_gestures import GestureSynth, Segment, Subject
from shared.models.bundle import Models
from shared.search import CollisionSearch, PointBox, SearchConfig, SearchResult


@pytest.fixture(scope="module")
def models():
    return Models.load()


def _waving_state(models):
    f = GestureSynth().clip([Segment("wave_both", 4.0)], Subject(), np.random.default_rng(0), noisy=False).features()
    z = models.gesture_encoder.encode_sequence(f)
    dec = models.decoder
    state = dec.init_state(dec.pose_std.apply(f[55:60]))
    return state, z[59]


def test_search_finds_an_inside_style_deterministically(models):
    state, z = _waving_state(models)
    cfg = SearchConfig(budget_ms=None, max_iterations=12)
    s = CollisionSearch(models.decoder, DEFAULT_BOUNDARY, cfg=cfg)
    assert s.collisions(state, z) > 0  # waving overhead crosses the ceiling
    a = s.search(state, z, [], np.random.default_rng(5))
    b = s.search(state, z, [], np.random.default_rng(5))
    np.testing.assert_array_equal(a.style, b.style)
    assert a.collisions < a.original_collisions
    assert a.evaluations == a.iterations * cfg.population


def test_budget_stops_the_search(models):
    state, z = _waving_state(models)
    ticks = iter(np.arange(0, 1, 0.004))  # a fake clock: 4 ms per reading
    s = CollisionSearch(models.decoder, DEFAULT_BOUNDARY, cfg=SearchConfig(budget_ms=10.0, gamma=-1.0),
                        clock=lambda: float(next(ticks)))
    r = s.search(state, z, [], np.random.default_rng(0))
    assert r.iterations <= 3 and not r.converged


def test_the_budget_counts_with_the_recent_generations(models):
    """After slow generations (the machine in a slow spell), a replan whose first generation was quick does not
    start a second that the recent ones say would overrun."""
    state, z = _waving_state(models)
    now = [0.0]
    s = CollisionSearch(models.decoder, DEFAULT_BOUNDARY, cfg=SearchConfig(budget_ms=25.0, gamma=-1.0),
                        clock=lambda: now[0])
    s.project = lambda *a, **k: (now.__setitem__(0, now[0] + step_s), CollisionSearch.project(s, *a, **k))[1]
    step_s = 0.004  # a generation of 4 ms: several fit in the budget
    assert s.search(state, z, [], np.random.default_rng(0)).iterations >= 4
    step_s = 0.018  # a slow spell: one generation a replan
    for _ in range(10):
        assert s.search(state, z, [], np.random.default_rng(0)).iterations == 1
    step_s = 0.006  # one quick generation: 6 ms + 1.25 x 18 ms (the recent 90th percentile) would overrun
    assert s.search(state, z, [], np.random.default_rng(0)).iterations == 1


def _search_with_a_stall(models, cfg: SearchConfig, stalled: int) -> SearchResult:
    """A replan on a fake clock: 3 ms a generation, generation `stalled` 6.5 ms longer."""
    state, z = _waving_state(models)
    now, calls = [0.0], [0]
    s = CollisionSearch(models.decoder, DEFAULT_BOUNDARY, cfg=cfg, clock=lambda: now[0])

    def project(*a, **k):
        now[0] += 0.003 + (0.0065 if calls[0] == stalled else 0.0)
        calls[0] += 1
        return CollisionSearch.project(s, *a, **k)

    s.project = project  # type: ignore[method-assign]
    return s.search(state, z, [], np.random.default_rng(0))


def test_a_generation_stalled_by_the_machine_keeps_the_replan_within_its_limit(models):
    """The machine takes the core away for a few ms about once in 1500 generations: wherever that stall lands, the
    replan ends within --search.limit-ms (without that rule, a stall on the last generation ends at 30.5 ms)."""
    cfg = SearchConfig(gamma=-1.0)
    elapsed = [_search_with_a_stall(models, cfg, stalled).elapsed_ms for stalled in range(12)]
    assert max(elapsed) <= cfg.limit_ms
    assert max(elapsed) > cfg.budget_ms  # some stall did land on a late generation
    assert max(_search_with_a_stall(models, replace(cfg, stall_ms=0.0), k).elapsed_ms for k in range(12)) > 30.0


def test_a_replan_fits_the_ticks_period():
    # the replan runs once the tick's command is out, in what is left of the period: at 30 Hz the defaults are that
    # (25 ms, 30 at most), at 60 Hz they would make the next tick late, so they are cut to 3/4 and 9/10 of 16.7 ms
    cfg = SearchConfig()
    assert cfg.within(1e3 / 30.0) == cfg
    fitted = cfg.within(1e3 / 60.0)
    assert (fitted.budget_ms, fitted.limit_ms) == (pytest.approx(12.5), pytest.approx(15.0))
    assert replace(cfg, budget_ms=None).within(1e3 / 60.0).budget_ms is None  # the iteration cap alone: no clock
    short = replace(cfg, budget_ms=5.0, limit_ms=8.0)
    assert short.within(1e3 / 60.0) == short  # a budget that fits already is the user's


def test_a_gliding_rollout_is_the_rollout_of_the_glided_styles(models):
    """The search projects a style as the robot's low-pass feeds it: from the current style, a fraction a a frame."""
    dec = models.decoder
    state = dec.init_state(np.zeros((dec.config.context_frames, 18)))
    rng = np.random.default_rng(0)
    z, z0 = rng.normal(size=(4, dec.config.n_style)), rng.normal(size=dec.config.n_style)
    w = 1 - 0.7 ** (np.arange(10) + 1)
    per_frame = z0 + w[None, :, None] * (z - z0)[:, None]
    np.testing.assert_allclose(dec.rollout(state, z, 10, (z0, 0.3)), dec.rollout(state, per_frame, 10), atol=1e-5)


def test_the_point_box_scores_at_once_what_cost_and_count_give(models):
    dec = models.decoder
    rng = np.random.default_rng(3)
    state = dec.init_state(np.zeros((5, 18)))
    poses = dec.pose_std.invert(dec.rollout(state, 2.0 * rng.normal(size=(16, dec.config.n_style)), 20))
    box = PointBox(DEFAULT_BOUNDARY, margin_m=0.05)
    cost, count = box.scores(poses)
    np.testing.assert_array_equal(cost, box.cost(poses))
    np.testing.assert_array_equal(count, box.count(poses))
    assert count.sum() > 0 and (cost > count).any()  # some candidates leave the box, more leave the shrunk box


def test_the_nearest_safe_pose_is_inside_and_nearer_than_any_safe_pose_drawn():
    # an arm outside the box goes to the nearest pose (weighted distance) with its points a margin inside: the
    # answer has unit limb vectors, its points inside, no safe pose drawn at random is nearer, and an arm already
    # inside is left where it is
    from shared.features import DEFAULT_GEOMETRY, arm_points, renormalize
    from shared.search import count_outside, nearest_inside

    rng = np.random.default_rng(3)
    weights = 1.0 / rng.uniform(0.25, 0.75, 9) ** 2
    safe = renormalize(rng.normal(size=(20000, 18)))
    inner = DEFAULT_BOUNDARY.shrunk(0.01)
    safe = safe[count_outside(safe[:, None], inner, DEFAULT_GEOMETRY) == 0]
    moved = 0
    for pose in renormalize(rng.normal(size=(40, 18))):
        for arm in (0, 1):
            cols = slice(9 * arm, 9 * arm + 9)
            x = nearest_inside(pose[cols], arm, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.01)
            assert x is not None
            np.testing.assert_allclose(np.linalg.norm(x.reshape(3, 3), axis=1), 1.0, atol=1e-9)
            full = pose.copy()
            full[cols] = x
            pts = arm_points(full, DEFAULT_GEOMETRY)[arm, 1:]
            assert np.all(pts > np.asarray(DEFAULT_BOUNDARY.lower_m) + 0.009)
            assert np.all(pts < np.asarray(DEFAULT_BOUNDARY.upper_m) - 0.009)
            d = float(np.sum(weights * (x - pose[cols]) ** 2))
            assert d <= float(np.min(np.sum(weights * (safe[:, cols] - pose[cols]) ** 2, axis=1))) + 1e-6
            moved += int(d > 1e-9)
    assert moved > 10  # the draw has arms outside
    inside = safe[0, :9]
    np.testing.assert_allclose(nearest_inside(inside, 0, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.0),
                               inside, atol=1e-6)
    assert nearest_inside(np.full(9, np.nan), 0, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.01) is None


@pytest.mark.parametrize(("arm", "limb"), [(0, (-1.0, 0.0, 0.0)), (1, (1.0, 0.0, 0.0)), (0, (0.0, 1.0, 0.0)),
                                         (1, (0.0, 0.0, 1.0))])
def test_an_arm_straight_along_a_walls_normal_finds_its_nearest_safe_pose(arm, limb):
    # a T-pose (a mocap recording's first frame), an arm straight up or ahead: every limb along the normal of the
    # wall it crosses, where the unit length's tangent gives the solver no way off the wall (before, no answer: the
    # relaxation's blend then stopped at the boundary); the answer is inside, and as near as the near-symmetric
    # poses' answers
    from shared.features import DEFAULT_GEOMETRY, arm_points, renormalize
    from shared.search import nearest_inside

    rng = np.random.default_rng(5)
    weights = 1.0 / rng.uniform(0.25, 0.75, 9) ** 2
    v = np.tile(limb, 3)
    x = nearest_inside(v, arm, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.03)
    assert x is not None
    pts = arm_points(np.tile(x, 2), DEFAULT_GEOMETRY)[arm, 1:]
    assert np.all(pts >= np.asarray(DEFAULT_BOUNDARY.lower_m) + 0.03 - 1e-6)
    assert np.all(pts <= np.asarray(DEFAULT_BOUNDARY.upper_m) - 0.03 + 1e-6)
    near = [nearest_inside(renormalize(np.tile(v, 2) + rng.normal(0.0, 0.02, 18))[:9], arm, DEFAULT_BOUNDARY,
                           DEFAULT_GEOMETRY, weights, 0.03) for _ in range(5)]
    d = float(np.sum(weights * (x - v) ** 2))
    assert all(n is not None for n in near)
    assert d <= 1.05 * max(float(np.sum(weights * (n - v) ** 2)) for n in near if n is not None)


def test_the_newton_solve_on_the_walls_is_slsqps_answer_and_answers_a_moving_arm_alone(monkeypatch):
    # the compiled Newton solve on the last answer's walls against SLSQP alone, cold (random arms) and warm (arms
    # that move smoothly across the box's walls, each tick started from its last answer, as the brain does): never
    # farther from the target than SLSQP's answer, within SLSQP's tolerance of it, inside; and on the moving arms
    # it answers nearly every tick without SLSQP
    import shared.search as search
    from shared.features import DEFAULT_GEOMETRY, arm_points, renormalize

    rng = np.random.default_rng(11)
    weights = 1.0 / rng.uniform(0.25, 0.75, 9) ** 2
    slsqp_calls = []
    minimize = search.minimize
    monkeypatch.setattr(search, "minimize", lambda *a, **k: slsqp_calls.append(1) or minimize(*a, **k))

    def check(v, arm, x, x_ref):
        assert x is not None and x_ref is not None
        d, d_ref = (float(np.sum(weights * (y - v) ** 2)) for y in (x, x_ref))
        assert d <= d_ref + 1e-5  # SLSQP stops at ftol 1e-5 and may rest a hair outside a wall
        np.testing.assert_allclose(x, x_ref, atol=3e-3)
        pose = np.tile(x, 2)
        pts = arm_points(pose, DEFAULT_GEOMETRY)[arm, 1:]
        assert np.all(pts >= np.asarray(DEFAULT_BOUNDARY.lower_m) + 0.03 - 1e-6)
        assert np.all(pts <= np.asarray(DEFAULT_BOUNDARY.upper_m) - 0.03 + 1e-6)

    for pose in renormalize(rng.normal(size=(60, 18))):
        for arm in (0, 1):
            v = pose[9 * arm: 9 * arm + 9]
            check(v, arm, search.nearest_inside(v, arm, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.03),
                  search.nearest_inside(v, arm, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.03, newton=False))
    moving = fallbacks = 0
    for _ in range(8):
        a0, vel = renormalize(rng.normal(size=(1, 18)))[0], rng.normal(size=18) * 0.05
        last: list[np.ndarray | None] = [None, None]
        last_ref: list[np.ndarray | None] = [None, None]
        for t in range(40):
            pose = renormalize((a0 + vel * t)[None])[0]
            for arm in (0, 1):
                v = pose[9 * arm: 9 * arm + 9]
                ref = search.nearest_inside(v, arm, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.03,
                                            start=last_ref[arm], newton=False)
                before = len(slsqp_calls)
                x = search.nearest_inside(v, arm, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, weights, 0.03, start=last[arm])
                check(v, arm, x, ref)
                moving += 1
                fallbacks += len(slsqp_calls) - before
                last[arm], last_ref[arm] = x, ref
    assert fallbacks <= 0.02 * moving


def test_the_newton_solve_lets_go_of_a_wall_that_pulls_and_refuses_too_many():
    # an arm inside the box given a wall to rest on: the wall's multiplier is negative, so it is let go and the
    # answer is the arm itself; more walls than the three limb vectors can rest on at once is left to SLSQP
    from shared.features import DEFAULT_GEOMETRY, renormalize
    from shared.nearest_kernel import solve_on_walls
    from shared.search import _arm_walls

    a, b = _arm_walls(0, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY, 0.03)
    arms = renormalize(np.random.default_rng(2).normal(size=(200, 18)))[:, :9]
    inside = arms[int(np.argmax(np.min(arms @ a.T + b, axis=1)))]  # the arm deepest inside
    assert np.all(a @ inside + b > 0.02)
    active = np.zeros(18, bool)
    active[int(np.argmin(a @ inside + b))] = True
    x, ok = solve_on_walls(inside, np.ones(9), a, b, inside, active)
    assert ok
    np.testing.assert_allclose(x, inside, atol=1e-9)
    _, ok = solve_on_walls(inside, np.ones(9), a, b, inside, np.ones(18, bool))
    assert not ok
