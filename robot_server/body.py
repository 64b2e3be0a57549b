"""The robot's body and scene as a safety model: the arms' capsules against the torso, the pedestal, the neck and head,
the other arm and the table, read from the robot's own MuJoCo model.

Two ways to the same figures, the signed distance of every arm capsule to every geom it may touch (negative is
penetration), and the arm points of eq. (32):
- a few configurations (the live checks, the last line): MuJoCo's own distance query, `mj_geomDistance`, per pair;
- many (the search's candidates, 100+ at once): compiled loops (`body_kernels`), forward kinematics of every body and a
  lower bound on each distance. The bound samples each arm capsule's axis every `spacing_m` and subtracts half a
  spacing, so it never overstates a clearance (the distance to a convex geom is 1-Lipschitz along the axis). Tests
  hold it to MuJoCo's.
(MuJoCo's collision margins are no distance query: `mj_collision` misses a capsule near a box's edge within the margin.)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from robot_server import body_kernels as kernels
from robot_server.retarget import JOINT_NAMES
from robot_server.sim import scene_path
from shared.errors import ConfigError

ARM_PARTS = ("upper_arm", "forearm", "hand")
SHOULDER_BODY = "upper_arm"
# torso frame (features: x right, y up, z forward) from the robot's world (x forward, y left, z up): torso = W @ world
WORLD_TO_TORSO = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


@functools.lru_cache(maxsize=4)
def _of_robot(robot: str, spacing_m: float) -> BodyModel:
    return BodyModel(mujoco.MjModel.from_xml_path(str(scene_path(robot))), spacing_m)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@dataclass(frozen=True)
class Obstacle:
    """A collidable geom an arm may touch, as a primitive in its body's frame."""

    name: str
    body: int
    kind: str  # box | capsule | sphere | cylinder
    pos: np.ndarray  # (3,) in the body frame
    rot: np.ndarray  # (3, 3) geom axes in the body frame
    size: np.ndarray  # box: half sizes; capsule/cylinder: (radius, half length); sphere: (radius,)


@dataclass(frozen=True)
class ArmCapsule:
    """One arm link's capsule: its axis endpoints in its body frame, radius, and where its samples sit."""

    name: str
    arm: int  # 0 left, 1 right
    body: int
    a: np.ndarray
    b: np.ndarray
    radius: float
    samples: int


_KINDS = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
          int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder"}


class BodyModel:
    """Forward kinematics and arm clearances of one MuJoCo robot, for batches of joint configurations."""

    exact_max = 12  # batches up to this size take MuJoCo's distance query; larger ones the compiled bound
    reach_m = 0.1  # distances are reported up to this; farther pairs as this

    @classmethod
    def of_robot(cls, robot: str = "plbm_bot", spacing_m: float = 0.02) -> BodyModel:
        """The safety model of a robot under assets/ (read once per process and robot)."""
        return _of_robot(robot, spacing_m)

    def __init__(self, model: mujoco.MjModel, spacing_m: float = 0.02) -> None:
        self.model = model
        self.spacing_m = spacing_m
        self.body_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(model.nbody)]
        self.parent = model.body_parentid.copy()
        self.body_pos = model.body_pos.copy()
        self.body_rot = np.stack([_quat_to_mat(q) for q in model.body_quat])
        actuated = [int(model.actuator_trnid[i, 0]) for i in range(model.nu)]
        names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in actuated)
        if names != JOINT_NAMES:
            raise ConfigError(f"the model's actuated joints {names} are not {JOINT_NAMES}")
        # (body, joint index in JOINT_NAMES order, axis, anchor) for every hinge, in the body's joint order
        self.hinges: list[list[tuple[int, np.ndarray, np.ndarray]]] = [[] for _ in range(model.nbody)]
        for k, j in enumerate(actuated):
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ConfigError(f"joint {names[k]} is not a hinge")
            self.hinges[int(model.jnt_bodyid[j])].append((k, model.jnt_axis[j] / np.linalg.norm(model.jnt_axis[j]),
                                                          model.jnt_pos[j].copy()))
        self.shoulders = [self.body_names.index(f"{SHOULDER_BODY}_{s}") for s in "lr"]
        self._statics()
        self.capsules = self._arm_capsules()
        self.obstacles = self._obstacles()
        self.pairs = self._pairs()  # (capsule index, obstacle index) or (capsule index, -1 - other capsule index)
        self.pairs = self._reachable(self.pairs)
        self.pair_names = [(self.capsules[c].name, self.obstacles[o].name if o >= 0 else self.capsules[-1 - o].name)
                           for c, o in self.pairs]
        self._geometry = self._geometry_table()
        self.tips = [self._site(f"hand_tip_{s}") for s in "lr"]
        self._elbow_wrist = [[self.body_names.index(f"{part}_{s}") for part in ("forearm", "hand")] for s in "lr"]
        # arm_points' table: the bodies of each arm's elbow, wrist and tip, the tip sites, the shoulders, the frame
        tip_bodies = [self.tips[arm][1] for arm in range(2)]
        point_bodies = [b for arm in range(2) for b in (*self._elbow_wrist[arm], tip_bodies[arm])]
        self._point_table: tuple[np.ndarray, np.ndarray, np.ndarray, int, int, np.ndarray] = (
            np.array(point_bodies), np.array(tip_bodies), np.array([self.tips[arm][2] for arm in range(2)]),
            self.shoulders[0], self.shoulders[1], np.ascontiguousarray(WORLD_TO_TORSO))
        # MuJoCo's side: its data, the geoms of every pair, the tip sites
        self._data = mujoco.MjData(model)
        self._qpos_adr = model.jnt_qposadr[model.actuator_trnid[:, 0]].copy()
        gid = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g): g for g in range(model.ngeom)}
        self._pair_geoms = [(gid[a], gid[b]) for a, b in self.pair_names]
        self._fromto = np.zeros(6)  # the distance query's nearest points (not read)
        self.levers = self._levers()

    def sweep_m(self, dq: np.ndarray) -> float:
        """An upper bound [m] on how far any point of the arms' capsules, their checked points and the moving
        obstacles (the head) can move when the joints turn by `dq` (12,), and so on how much any pair's clearance
        can change: a point at most r from a hinge's axis moves at most r |dq| (arc over chord), and the turns add."""
        return float(self.levers @ np.abs(np.asarray(dq, dtype=np.float64)))

    def _levers(self) -> np.ndarray:
        """Per joint, the largest distance from its hinge's anchor to any point it moves, over every configuration:
        the anchor-to-anchor distances along the chain to the point's body are rigid (each hinge turns about its own
        anchor), so their sum plus the last anchor's distance to the point bounds it (at q = 0, all rigid)."""
        pos, rot = self.fk(np.zeros((1, len(JOINT_NAMES))))
        pos, rot = pos[0], rot[0]
        anchors: dict[int, np.ndarray] = {}  # joint -> anchor in the world at q = 0
        chain: list[list[int]] = [[] for _ in range(len(self.parent))]  # the hinges moving each body, root first
        for b in range(1, len(self.parent)):
            chain[b] = [*chain[self.parent[b]], *(k for k, _, _ in self.hinges[b])]
            for k, _, anchor in self.hinges[b]:
                anchors[k] = pos[b] + rot[b] @ anchor
        points: list[tuple[int, np.ndarray, float]] = []  # (body, world point at q = 0, radius around it)
        for cap in self.capsules:
            points += [(cap.body, pos[cap.body] + rot[cap.body] @ e, cap.radius) for e in (cap.a, cap.b)]
            points.append((cap.body, pos[cap.body], 0.0))  # the elbow and wrist points of eq. (32)
        for _, body, site in self.tips:
            points.append((body, pos[body] + rot[body] @ site, 0.0))
        for obs in self.obstacles:
            if obs.body in self._moving_bodies:
                extent = float(np.linalg.norm(obs.size)) if obs.kind == "box" else float(np.sum(obs.size))
                points.append((obs.body, pos[obs.body] + rot[obs.body] @ obs.pos, extent))
        levers = np.zeros(len(JOINT_NAMES))
        for body, x, radius in points:
            ks = chain[body]
            for i, k in enumerate(ks):
                path = sum(float(np.linalg.norm(anchors[ks[j + 1]] - anchors[ks[j]])) for j in range(i, len(ks) - 1))
                levers[k] = max(levers[k], path + float(np.linalg.norm(x - anchors[ks[-1]])) + radius)
        return levers

    # -- construction ------------------------------------------------------------------------------------------------
    def _geom_frame(self, g: int) -> tuple[np.ndarray, np.ndarray]:
        return self.model.geom_pos[g].copy(), _quat_to_mat(self.model.geom_quat[g])

    def _arm_capsules(self) -> list[ArmCapsule]:
        out = []
        for arm, side in enumerate("lr"):
            for part in ARM_PARTS:
                name = f"{part}_{side}"
                g = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)
                if g < 0 or self.model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
                    raise ConfigError(f"the robot has no capsule geom {name!r} for its arm")
                pos, rot = self._geom_frame(g)
                half = float(self.model.geom_size[g, 1])
                a, b = pos - half * rot[:, 2], pos + half * rot[:, 2]
                samples = max(2, int(np.ceil(2 * half / self.spacing_m)) + 1)
                out.append(ArmCapsule(name, arm, int(self.model.geom_bodyid[g]), a, b,
                                      float(self.model.geom_size[g, 0]), samples))
        return out

    def _obstacles(self) -> list[Obstacle]:
        arm_geoms = {c.name for c in self.capsules}
        out = []
        for g in range(self.model.ngeom):
            name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            if name in arm_geoms or (self.model.geom_contype[g] == 0 and self.model.geom_conaffinity[g] == 0):
                continue
            kind = _KINDS.get(int(self.model.geom_type[g]))
            if kind is None:
                continue  # the floor plane: out of the arms' reach on a seated robot
            pos, rot = self._geom_frame(g)
            size = self.model.geom_size[g].copy()
            size = {"box": size, "capsule": size[:2], "cylinder": size[:2], "sphere": size[:1]}[kind]
            out.append(Obstacle(name, int(self.model.geom_bodyid[g]), kind, pos, rot, size))
        return out

    def _excluded(self, b1: int, b2: int) -> bool:
        sig = set(int(s) for s in self.model.exclude_signature)
        return ((b1 << 16) + b2) in sig or ((b2 << 16) + b1) in sig or self.parent[b1] == b2 or self.parent[b2] == b1

    def _pairs(self) -> list[tuple[int, int]]:
        pairs = []
        for c, cap in enumerate(self.capsules):
            for o, obs in enumerate(self.obstacles):
                if not self._excluded(cap.body, obs.body):
                    pairs.append((c, o))
            for d, other in enumerate(self.capsules):
                if cap.arm == 0 and other.arm == 1 and not self._excluded(cap.body, other.body):
                    pairs.append((c, -1 - d))
        return pairs

    def _reachable(self, pairs: list[tuple[int, int]]) -> list[tuple[int, int]]:
        """The pairs an arm can reach at all: a static obstacle farther from the shoulder than the capsule can ever be
        is dropped (the audience across the table, whose zone is the boundary's job; the pedestal for an upper arm).
        At zero every arm hangs straight, where each capsule is as far from its shoulder as it can get."""
        pos, rot = self.fk(np.zeros((1, len(JOINT_NAMES))))
        keep = []
        for c, o in pairs:
            cap = self.capsules[c]
            if o >= 0 and self.obstacles[o].body not in self._moving_bodies:
                shoulder = pos[:, self.shoulders[cap.arm]]
                ends = [pos[0, cap.body] + rot[0, cap.body] @ e for e in (cap.a, cap.b)]
                reach = max(float(np.linalg.norm(e - shoulder[0])) for e in ends) + cap.radius + 0.05
                if self._point_sdf(o, shoulder[0], pos[0], rot[0]) > reach:
                    continue
            keep.append((c, o))
        return keep

    def _site(self, name: str) -> tuple[int, int, np.ndarray]:
        """A site's id, its body and its position in that body."""
        s = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)
        if s < 0:
            raise ConfigError(f"the robot has no site {name!r}")
        return s, int(self.model.site_bodyid[s]), self.model.site_pos[s].copy()

    # -- kinematics --------------------------------------------------------------------------------------------------
    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, nbody, 3) and rotations (N, nbody, 3, 3) of every body for joint angles (N, 12)."""
        q = np.ascontiguousarray(np.atleast_2d(np.asarray(q, dtype=np.float64)))
        return kernels.fk(q, *self._kinematics)

    def _statics(self) -> None:
        """World poses of the bodies no joint moves, once; the bodies FK has to visit."""
        n = len(self.parent)
        pos, rot = np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1))
        moved = np.zeros(n, dtype=bool)
        for b in range(1, n):
            p = self.parent[b]
            moved[b] = moved[p] or bool(self.hinges[b])
            rot[b] = rot[p] @ self.body_rot[b]
            pos[b] = pos[p] + rot[p] @ self.body_pos[b]
        self._static_pos, self._static_rot = pos, rot
        self._moving_bodies = [b for b in range(1, n) if moved[b]]
        joint, axis, anchor = zip(*(h for b in range(n) for h in self.hinges[b]), strict=True)
        self._kinematics = (np.array(self._moving_bodies, dtype=np.int64), self.parent.astype(np.int64),
                            self.body_pos, self.body_rot, pos, rot,
                            np.cumsum([0] + [len(h) for h in self.hinges], dtype=np.int64),
                            np.array(joint, dtype=np.int64), np.array(axis), np.array(anchor))

    def evaluate(self, q: np.ndarray, exact: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The clearance of every pair (N, n_pairs), at most `reach_m`, and the arm points (N, 2, 3, 3) of joint
        angles (N, 12): the compiled bound, and for a few configurations (or `exact`) MuJoCo's distance query on
        every pair the bound puts within `reach_m`. The bound never exceeds a non-negative distance and is negative
        at every contact (tests), so the exact clearances equal MuJoCo's for all pairs, at a fraction of the cost."""
        q = np.atleast_2d(np.asarray(q, dtype=np.float64))
        frames = self.fk(q)
        out = np.minimum(self.clearance(q, frames=frames), self.reach_m)
        if exact if exact is not None else len(q) <= self.exact_max:
            self._exact(q, out)
        return out, self.arm_points(q, frames)

    def _exact(self, q: np.ndarray, out: np.ndarray) -> None:
        """Replace the bound by MuJoCo's distance in `out` wherever it is within `reach_m`, in place."""
        m, d, reach, fromto, geoms = self.model, self._data, self.reach_m, self._fromto, self._pair_geoms
        rows, cols = np.nonzero(out < reach)
        found = []
        posed = -1
        for i, k in zip(rows.tolist(), cols.tolist(), strict=True):  # row by row
            if i != posed:
                d.qpos[self._qpos_adr] = q[i]
                mujoco.mj_kinematics(m, d)
                posed = i
            a, b = geoms[k]
            found.append(mujoco.mj_geomDistance(m, d, a, b, reach, fromto))
        out[rows, cols] = np.minimum(found, reach)

    def arm_points(self, q: np.ndarray, frames: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Elbows, wrists and hand tips (N, 2, 3, 3) in the torso frame (shoulder-centred), as eq. (32) takes them."""
        pos, rot = frames if frames is not None else self.fk(q)
        return kernels.arm_points(pos, rot, *self._point_table).reshape(len(pos), 2, 3, 3)

    def clearance(self, q: np.ndarray, frames: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The bound: lower bounds on the signed distance [m] of every pair in `pairs` (N, n_pairs) for joint
        angles (N, 12), at most `reach_m`. `frames` passes the `fk` of q when the caller has it."""
        pos, rot = frames if frames is not None else self.fk(q)
        return kernels.clearance(pos, rot, *self._geometry)

    def _geometry_table(self) -> tuple[Any, ...]:
        """The capsules, obstacles, pairs and reach as `kernels.clearance` takes them. A capsule's slack is its radius
        and half its sample spacing (a point between two samples is at most that much nearer)."""
        caps, obs = self.capsules, self.obstacles
        slack = [c.radius + 0.5 * float(np.linalg.norm(c.b - c.a)) / max(c.samples - 1, 1) for c in caps]
        size = np.zeros((max(len(obs), 1), 3))
        for i, o in enumerate(obs):
            size[i, : len(o.size)] = o.size
        ints = functools.partial(np.array, dtype=np.int64)
        return (ints([c.body for c in caps]), np.array([c.a for c in caps]), np.array([c.b for c in caps]),
                np.array([c.radius for c in caps]), ints([c.samples for c in caps]), np.array(slack),
                ints([o.body for o in obs] or [0]), ints([kernels.KIND_CODES[o.kind] for o in obs] or [0]),
                np.array([o.pos for o in obs] or [np.zeros(3)]), np.array([o.rot for o in obs] or [np.eye(3)]), size,
                ints([c for c, _ in self.pairs]), ints([o for _, o in self.pairs]), self.reach_m)

    def _point_sdf(self, o: int, point: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> float:
        """Signed distance of a world point (3,) to obstacle o, its body at (pos, rot) (one configuration's fk)."""
        obs = self.obstacles[o]
        centre = pos[obs.body] + rot[obs.body] @ obs.pos
        local = (point - centre) @ (rot[obs.body] @ obs.rot)
        size = np.zeros(3)
        size[: len(obs.size)] = obs.size
        return float(kernels.primitive_sdf(kernels.KIND_CODES[obs.kind], size, *local))
