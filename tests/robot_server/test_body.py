"""The body-aware safety model: its clearances against MuJoCo's own distances, the batched retargeting, the search
against it, and the last line driving an arm into the torso and into the table."""

import mujoco
import numpy as np
import pytest

from robot_server.body import BodyModel
from robot_server.brain import rest_pose
from robot_server.pipeline import JointCommand
from robot_server.retarget import JointLimits, Retargeter, forward, retarget_batch
from robot_server.safety import BodyConstraint, JointGuard, SafetyConfig, velocity_limited
from robot_server.sim import SimRobot
from shared.boundary import DEFAULT_BOUNDARY, UNBOUNDED
from shared.features import renormalize


@pytest.fixture(scope="module")
def robot():
    return SimRobot()


@pytest.fixture(scope="module")
def body():
    return BodyModel.of_robot()


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_the_batched_bound_never_overstates_mujocos_distance(robot, body):
    rng = np.random.default_rng(0)
    lim = robot.limits()
    q = rng.uniform(lim.lower, lim.upper, (300, 12))
    exact, points_exact = body.evaluate(q, exact=True)  # MuJoCo's mj_geomDistance per pair
    bound, points = body.evaluate(q, exact=False)  # the compiled bound the search uses
    np.testing.assert_allclose(points, points_exact, atol=1e-9)  # the same kinematics
    # a lower bound on every clearance, and no contact missed. How deep a contact goes is not compared: from MuJoCo
    # 4.1 on, a deep interpenetration's depth is the translation that separates the pair, which no point bounds
    assert np.all(bound[exact >= 0] <= exact[exact >= 0] + 1e-9)
    assert np.all(bound[exact < 0] < 0) and (exact < 0).sum() > 30
    separated = (exact > 0) & (exact < body.reach_m)
    assert separated.sum() > 300
    assert np.all(bound[separated] >= exact[separated] - 0.5 * body.spacing_m - 1e-6)  # at most half a spacing


def test_the_exact_path_is_mujocos_distance(robot, body):
    m, d = robot.model, robot.data
    q = np.random.default_rng(1).uniform(robot.limits().lower, robot.limits().upper, (60, 12))
    got = np.vstack([body.evaluate(q[i : i + 10])[0] for i in range(0, 60, 10)])  # ten at a time: the exact path
    fromto = np.zeros(6)
    for i, qi in enumerate(q):
        d.qpos[robot.qpos_adr] = qi
        mujoco.mj_kinematics(m, d)
        for k, (g1, g2) in enumerate(body.pair_names):
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in (g1, g2)]
            assert got[i, k] == pytest.approx(min(mujoco.mj_geomDistance(m, d, *ids, 1.0, fromto), body.reach_m))
    # the path asks MuJoCo only for the pairs the bound puts within reach: both kinds, and contacts, were met here
    assert (got < 0).sum() > 5 and (got == body.reach_m).mean() > 0.5


def test_the_pairs_follow_the_model(body):
    names = set(body.pair_names)
    assert ("forearm_r", "torso") in names and ("hand_l", "hand_r") in names and ("hand_r", "table") in names
    assert ("upper_arm_l", "torso") not in names  # excluded in the model: the shoulder sits in the torso
    assert ("hand_r", "hand_l") not in names  # each arm-arm pair once
    assert not any(a[-2:] == o[-2:] for a, o in names if o.endswith(("_l", "_r")))  # no arm against itself


def test_batched_retargeting_equals_the_retargeter():
    lim = JointLimits.default()
    rng = np.random.default_rng(1)
    poses = renormalize(rng.normal(size=(400, 18)))
    expected = np.stack([Retargeter(lim)(p) for p in poses])
    np.testing.assert_allclose(retarget_batch(poses, lim), expected, atol=1e-9)


def test_velocity_limited_trajectories():
    q = np.zeros((2, 5, 12))
    q[:, :, 3] = 1.0
    out = velocity_limited(q, np.zeros(12), 0.1)
    np.testing.assert_allclose(out[0, :, 3], [0.1, 0.2, 0.3, 0.4, 0.5])


def _right_arm(upper, fore, hand, base=None):
    pose = (rest_pose() if base is None else base).copy()
    pose[9:] = np.concatenate([_unit(upper), _unit(fore), _unit(hand)])
    return pose


# torso frame: x right, y up, z forward. The right forearm swung across the chest goes through the torso; the arm
# reaching forward and down puts the hand into the table top.
INTO_TORSO = _right_arm([0.05, -1.0, 0.05], [-1.0, 0.0, 0.1], [-1.0, 0.0, 0.0])
INTO_TABLE = _right_arm([0.0, -0.45, 0.9], [0.0, -0.7, 0.7], [0.0, -1.0, 0.1])


def _drive(target, guard):
    """Move from the rest pose to the target over 1 s and hold it 0.5 s; the executed contacts and clearances."""
    start = rest_pose()
    joints = JointCommand(JointLimits.default(), 30.0, 4.0, initial_pose=start, guard=guard)
    sim = SimRobot()
    sim.data.qpos[sim.qpos_adr] = joints.safety.last
    body = BodyModel.of_robot()
    worst = np.inf
    for k in range(45):
        w = min(1.0, k / 30)
        q = joints(renormalize(start + w * (target - start)))
        sim.step_tick(q)
        worst = min(worst, float(body.clearance(sim.qpos[None]).min()))
    _drive.last_q = q
    return sim.contacts, worst


@pytest.mark.parametrize(("target", "kind"), [(INTO_TORSO, "self"), (INTO_TABLE, "table")])
def test_the_last_line_keeps_the_executed_arm_clear(target, kind):
    body = BodyModel.of_robot()
    contacts, _ = _drive(target, guard=None)
    assert getattr(contacts, kind) > 0  # without the last line the arm really goes in
    guard = JointGuard(body, UNBOUNDED, SafetyConfig())
    contacts, worst = _drive(target, guard)
    assert contacts.as_dict() == {"table": 0, "audience": 0, "self": 0}
    assert guard.cut > 0
    assert worst > -0.01  # the conservative bound on the executed motion: at most its own slack inside


def test_the_body_constraint_sees_what_the_points_do_not(body):
    """A pose whose points are inside the box but whose forearm is in the torso is a violation for the body model."""
    lim = JointLimits.default()
    cons = BodyConstraint(body, DEFAULT_BOUNDARY, lim, 4.0 / 30.0, SafetyConfig())
    cons.q_now = Retargeter(lim)(INTO_TORSO)
    still = np.repeat(INTO_TORSO[None, None], 8, axis=1)  # (1, 8, 18): held
    free = np.repeat(rest_pose()[None, None], 8, axis=1)
    assert cons.points.count(still)[0] == 0  # the paper's test passes it
    cost, count = cons.scores(still)
    assert count[0] > 0
    cons.q_now = Retargeter(lim)(rest_pose())
    cost_free, count_free = cons.scores(free)
    assert count_free[0] == 0 and cost_free[0] < cost[0]


def test_a_steps_sweep_bounds_every_points_motion_and_every_clearance_change(robot, body):
    """`sweep_m` may never understate how far a point moves or a clearance changes: random configurations, random
    steps up to a tick's velocity limit and beyond, MuJoCo's distances on both ends."""
    rng = np.random.default_rng(3)
    lim = robot.limits()
    q0 = rng.uniform(lim.lower, lim.upper, (200, 12))
    dq = rng.uniform(-1.0, 1.0, (200, 12)) * rng.choice([0.02, 0.13, 0.5], (200, 1))
    q1 = q0 + dq
    d0, p0 = body.evaluate(q0, exact=True)
    d1, p1 = body.evaluate(q1, exact=True)
    sweep = np.array([body.sweep_m(v) for v in dq])
    moved = np.linalg.norm(p1 - p0, axis=-1).reshape(len(q0), -1).max(axis=1)
    assert np.all(moved <= sweep + 1e-9)
    near = (d0 < body.reach_m) & (d1 < body.reach_m)  # both ends within the reported range
    assert np.all(np.abs(d1 - d0)[near] <= np.repeat(sweep[:, None], d0.shape[1], axis=1)[near] + 1e-9)
    assert np.median(moved / sweep) > 0.05  # and it is no vacuous bound


def test_the_last_lines_shortcut_decides_as_the_full_check(body):
    """The guard's shortcut (no step check from far enough away) gives the same targets as checking every step."""
    lim = JointLimits.default()
    full = JointGuard(body, DEFAULT_BOUNDARY, SafetyConfig())
    full.body = type("NoShortcut", (), {"evaluate": body.evaluate, "sweep_m": lambda self, dq: np.inf})()
    fast = JointGuard(body, DEFAULT_BOUNDARY, SafetyConfig())
    rng = np.random.default_rng(4)
    q_full = q_fast = Retargeter(lim)(rest_pose())
    shortcuts = 0
    for _ in range(400):  # a random walk, slow and up to the velocity limit, into the body and the table and back
        step = rng.choice([0.003, 0.03, 4.0 / 30.0])
        target = np.clip(q_fast + rng.uniform(-step, step, 12), lim.lower, lim.upper)
        a, cut_a = full(q_full, target)
        calls = fast.cut
        b, cut_b = fast(q_fast, target)
        np.testing.assert_allclose(a, b, atol=1e-12)
        assert cut_a == cut_b and fast.cut == calls + int(cut_b)
        d0 = float(body.evaluate(q_fast[None])[0].min())
        shortcuts += int(d0 - body.sweep_m(target - q_fast) >= fast.cfg.guard_margin_m and not cut_b)
        q_full = q_fast = b
    assert full.cut > 0 and 0 < shortcuts < 400


def test_each_compiled_kernel_is_compiled_once_before_any_tick(robot, body):
    """What the robot's ticks pass the compiled kernels has the types the start-up compiles for: a new type would be
    compiled inside a tick (seconds, the robot stalls). After `compile_kernels`, the live robot's calls (its model's
    limits, a pipeline's ticks) add no signature."""
    from robot_server import body_kernels, retarget, safety
    from robot_server.brain import StyleInput
    from robot_server.pipeline import Pipeline, PipelineConfig
    from shared.associator import Associator, AssociatorConfig
    from shared.data.synth_gestures import GestureSynth, Segment, Subject
    from shared.models import rollout_kernel
    from shared.models.bundle import Models

    safety.compile_kernels(body)
    kernels = [f for mod in (body_kernels, retarget, safety, rollout_kernel)
               for f in vars(mod).values() if hasattr(f, "signatures")]
    assert len(kernels) >= 10
    before = {f: len(f.signatures) for f in kernels}
    assert all(n <= 1 for n in before.values()), before  # 0: called only from compiled code
    m = Models.load()
    feats = GestureSynth().clip([Segment("reach", 3.0)], Subject(), np.random.default_rng(0), noisy=False).features()
    z = m.gesture_encoder.encode_sequence(feats)
    pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z.shape[1]))),
                    PipelineConfig.offline(search=True, safety=SafetyConfig()), DEFAULT_BOUNDARY, robot.limits(),
                    robot.qpos)
    for t in range(len(z)):
        pipe.step(StyleInput(z[t], None))
    assert pipe.brain.counters.replans > 0
    assert {f: len(f.signatures) for f in kernels} == before


def test_the_last_line_checks_the_path_from_where_the_lagging_arm_is(body):
    """The servo holds a fast arm about 0.1 s behind its target, so the arm runs from the measured joints, not from
    the last target. Random cases near the boundary where the step from the last target is clear but the path from
    the measured joints is not: the last line cuts, and what it sends is clear from the measured joints (or an escape
    within one velocity-limited step of the last target)."""
    lim = JointLimits.default()
    guard = JointGuard(body, DEFAULT_BOUNDARY, SafetyConfig(), lim)
    rng = np.random.default_rng(5)

    def clear(a, b):
        path = a + guard.along[:, None] * (b - a)
        d, pts = body.evaluate(np.vstack([a[None], path]), exact=True)
        return bool(np.all(guard.slack(d, pts) >= 0.0))

    found = 0
    for _ in range(10000):
        last = rng.uniform(lim.lower, lim.upper)
        target = np.clip(last + rng.uniform(-1.0, 1.0, 12) * guard.step_rad, lim.lower, lim.upper)
        measured = np.clip(last - rng.uniform(0.0, 0.35, 12) * np.sign(target - last), lim.lower, lim.upper)
        if not clear(last, target) or clear(measured, target) or not clear(measured, measured):
            continue
        escapes = guard.escapes
        q, cut = guard(last, target, measured)
        assert cut
        assert clear(measured, q) or guard.escapes == escapes + 1
        assert np.all(np.abs(q - last) <= guard.step_rad + 1e-12)
        assert guard(last, target)[0] is target or not clear(last, target)  # from the last target it would pass
        found += 1
        if found == 4:
            break
    assert found == 4


def _left_arm(upper, fore, hand, base):
    pose = base.copy()
    pose[:9] = np.concatenate([_unit(upper), _unit(fore), _unit(hand)])
    return pose


@pytest.mark.parametrize("mode", ["slide", "cut"])
def test_the_last_line_stops_only_the_arm_that_meets_a_limit(body, mode):
    """The right forearm swings into the torso while the left arm rises out to the side, clear of everything: both
    ways keep the executed arms out of contact; sliding lets the left arm arrive (the whole step, both arms, was cut
    before, so the free arm stood still with the blocked one)."""
    target = _left_arm([-0.7, -0.7, 0.0], [-0.7, -0.7, 0.0], [-0.7, -0.7, 0.0], INTO_TORSO)
    guard = JointGuard(body, UNBOUNDED, SafetyConfig(guard_mode=mode))
    contacts, worst = _drive(target, guard)
    assert contacts.as_dict() == {"table": 0, "audience": 0, "self": 0} and worst > -0.01
    assert guard.cut > 0
    left = np.abs(forward(_drive.last_q)[:9] - target[:9]).max()  # the left arm's directions
    if mode == "slide":
        assert guard.slid > 0 and left < 0.02
    else:
        assert left > 0.2


def test_the_last_line_slides_along_two_limits_met_at_once(body):
    """A waving right arm (a Kinect capture, anchored decoding at 70% of the frames) whose step would take its points
    out of the last line's box where another limit pulls the other way: corrected along one gradient at a time, the
    slide zigzagged between the two and the step was cut, both arms standing still. Now each correction leaves the
    limits met before as they are: the right arm slides, the left keeps its whole step, the path is clear."""
    start = np.array([0.0, 0.0, -0.0643, 0.471, -0.7357, 0.3901, 0.0982, 0.7584, -2.3253, 1.1624, 0.3026, -0.8644])
    last = np.array([0.0, 0.0, -0.0798, 0.505, -0.8188, 0.3992, 0.0943, 0.7975, -2.2885, 1.1814, 0.1812, -0.7382])
    target = np.array([0.0, 0.0, -0.0851, 0.508, -0.8369, 0.3979, 0.1051, 0.6641, -2.1551, 1.048, 0.3146, -0.6049])
    guard = JointGuard(body, DEFAULT_BOUNDARY, SafetyConfig())
    q, changed = guard(last, target, start)
    assert changed and guard.slid == 1 and guard.escapes == 0
    np.testing.assert_array_equal(q[2:7], target[2:7])  # the left arm meets nothing: its whole step
    assert np.abs(q[7:] - target[7:]).max() > 1e-3  # the right arm slid
    paths = start + guard.along[:, None] * (q - start)
    d, pts = body.evaluate(paths, exact=True)
    assert guard.slack(d, pts).min() >= 0.0
