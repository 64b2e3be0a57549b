"""Analytic retargeting from the six limb vectors to the PLBM bot's joint angles, and its forward kinematics.

Torso frame (features): x right, y up, z forward. Robot world: x forward, y the robot's left, z up. Each arm is
shoulder pitch (about y) -> roll (about x) -> yaw (about the upper arm) -> elbow (about -y) -> wrist (about -y);
at zero every link points straight down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.compiled import compiled

TORSO_TO_WORLD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # world = M @ torso
ARM_JOINTS: tuple[str, ...] = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow", "wrist")
JOINT_NAMES: tuple[str, ...] = ("neck_yaw", "neck_pitch", *(f"{j}_l" for j in ARM_JOINTS),
                                *(f"{j}_r" for j in ARM_JOINTS))
DOWN = np.array([0.0, 0.0, -1.0])
TIE_RAD = 1e-9  # shoulder solutions whose costs differ by less are equal: the first is taken
CONTINUITY = 0.01  # weight of a shoulder solution's squared joint distance [rad^2] from the last one, against its
# squared direction error: a flip of 3 rad in three joints (27 rad^2) costs 0.27, one link about 30 degrees off
SINGULAR_REACH = 0.1  # below this |upper arm x world (x, z)| the shoulder's pitch glides to the last one


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class JointLimits:
    """Lower and upper joint limits [rad] in `JOINT_NAMES` order (read from the MuJoCo model)."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        # contiguous float64, whatever they were read from: the compiled retargeting takes one array type
        object.__setattr__(self, "lower", np.ascontiguousarray(self.lower, dtype=np.float64))
        object.__setattr__(self, "upper", np.ascontiguousarray(self.upper, dtype=np.float64))

    @classmethod
    def default(cls) -> JointLimits:
        """The limits written in plbm_bot.xml."""
        arm_l = [(-3.0, 1.0), (-0.8, 2.8), (-2.8, 2.8), (0.0, 2.6), (-1.2, 1.2)]
        arm_r = [(-3.0, 1.0), (-2.8, 0.8), (-2.8, 2.8), (0.0, 2.6), (-1.2, 1.2)]
        lim = np.array([(-1.2, 1.2), (-0.5, 0.6), *arm_l, *arm_r])
        return cls(lim[:, 0], lim[:, 1])


@compiled
def _arm_from_shoulder(pitch: float, roll: float, f: np.ndarray, h: np.ndarray, prev_yaw: float, out: np.ndarray
                       ) -> None:
    """One shoulder solution's arm, into out (5,): the forearm direction in the shoulder frame gives the elbow and
    the yaw (kept from before where the arm is straight), the hand's in the forearm frame the wrist."""
    cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    f0, f1, f2 = _to_shoulder(cp, sp, cr, sr, f)
    elbow = np.arccos(min(max(-f2, -1.0), 1.0))
    yaw = np.arctan2(f1, f0) if np.sin(elbow) > 0.05 else prev_yaw
    k0, k1, k2 = _to_shoulder(cp, sp, cr, sr, h)
    cy, sy = np.cos(yaw), np.sin(yaw)
    m0, m2 = cy * k0 + sy * k1, k2  # Rz(yaw)^T k (its y part does not reach the wrist angle)
    ce, se = np.cos(elbow), np.sin(elbow)
    out[0], out[1], out[2], out[3] = pitch, roll, yaw, elbow
    out[4] = np.arctan2(ce * m0 + se * m2, -(-se * m0 + ce * m2))  # Ry(-elbow)^T m


@compiled
def _to_shoulder(cp: float, sp: float, cr: float, sr: float, v: np.ndarray) -> tuple[float, float, float]:
    """(Ry(p) Rx(r))^T v: a world direction in the shoulder's frame, from the cosines and sines of p and r."""
    g0, g2 = cp * v[0] - sp * v[2], sp * v[0] + cp * v[2]
    return g0, cr * v[1] + sr * g2, -sr * v[1] + cr * g2


@compiled
def _pose_error(q: np.ndarray, u: np.ndarray, f: np.ndarray, h: np.ndarray) -> float:
    """Squared distance of the upper-arm, forearm and hand directions of arm angles q (5,) from u, f and h (world,
    unit): each link's direction is -(its rotation's third column), the rotations composed as `arm_directions`."""
    cp, sp, cr, sr = np.cos(q[0]), np.sin(q[0]), np.cos(q[1]), np.sin(q[1])
    # the columns of Ry(p) Rx(r): x = (a0, a1, a2), y = (b0, b1, b2), z = (c0, c1, c2)
    a0, a1, a2 = cp, 0.0, -sp
    b0, b1, b2 = sp * sr, cr, cp * sr
    c0, c1, c2 = sp * cr, -sr, cp * cr
    err = (c0 + u[0]) ** 2 + (c1 + u[1]) ** 2 + (c2 + u[2]) ** 2
    cy, sy = np.cos(q[2]), np.sin(q[2])  # x Rz(yaw): x and y turn, z stays
    a0, a1, a2, b0, b1, b2 = (cy * a0 + sy * b0, cy * a1 + sy * b1, cy * a2 + sy * b2,
                              -sy * a0 + cy * b0, -sy * a1 + cy * b1, -sy * a2 + cy * b2)
    ce, se = np.cos(-q[3]), np.sin(-q[3])  # x Ry(-elbow): x and z turn
    a0, a1, a2, c0, c1, c2 = (ce * a0 - se * c0, ce * a1 - se * c1, ce * a2 - se * c2,
                              se * a0 + ce * c0, se * a1 + ce * c1, se * a2 + ce * c2)
    err += (c0 + f[0]) ** 2 + (c1 + f[1]) ** 2 + (c2 + f[2]) ** 2
    cw, sw = np.cos(-q[4]), np.sin(-q[4])  # x Ry(-wrist)
    c0, c1, c2 = sw * a0 + cw * c0, sw * a1 + cw * c1, sw * a2 + cw * c2
    err += (c0 + h[0]) ** 2 + (c1 + h[1]) ** 2 + (c2 + h[2]) ** 2
    return err


@compiled
def arm_angles(u: np.ndarray, f: np.ndarray, h: np.ndarray, prev: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               out: np.ndarray) -> bool:
    """Joint angles of one arm into out (5,), within its limits (lower, upper (5,)), from unit upper-arm, forearm and
    hand directions in the world frame and the arm's previous angles `prev` (5,) (see `_arm_angles`); whether the
    limits cut the solution taken."""
    return _arm_angles(u, f, h, prev, lower, upper, np.empty((3, 7)), out)


@compiled
def _arm_angles(u: np.ndarray, f: np.ndarray, h: np.ndarray, prev: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                cands: np.ndarray, out: np.ndarray) -> bool:
    """`arm_angles` into out (5,), with scratch space for the three solutions (3, 7); whether the limits cut it.

    The shoulder's (pitch, roll) that point the upper arm along u are (p, r) and (p + pi, +-pi - r). Of the three,
    clipped to the limits, the one taken is the nearest to the directions asked for, plus `CONTINUITY` x its squared
    joint distance from `prev`: a pose the limits let two solutions reach nearly alike keeps the arm on the branch it
    is on, instead of a flip of the whole shoulder (2-4 rad) the velocity limit would turn into a swing of a second.
    Near the shoulder's singularity (the upper arm along the pitch axis, where the pitch is free and a small change of
    u turns it fast) the pitch glides to the previous one, and the roll is the one that points the arm best."""
    reach = np.hypot(u[0], u[2])
    pitch = np.arctan2(-u[0], -u[2]) if reach > 1e-12 else prev[0]
    w = min(reach / SINGULAR_REACH, 1.0)
    roll0 = np.arctan2(u[1], reach)  # the exact pitch's roll
    dist = cands[:, 5]  # the scratch's last two columns: each solution's squared distance from prev, and whether
    clipped = cands[:, 6]  # the limits cut it (1.0)
    for i in range(3):
        dist[i], clipped[i] = 0.0, 0.0
        p = pitch if i == 0 else _wrap(pitch + np.pi)
        if w < 1.0:  # near the singularity: the pitch glides to the last one, the roll points the arm best for it
            p = prev[0] + w * _wrap(p - prev[0])
            roll = np.arctan2(u[1], -(u[0] * np.sin(p) + u[2] * np.cos(p)))
        else:
            p = prev[0] + _wrap(p - prev[0])  # the same angle, written nearest the last one
            roll = roll0 if i == 0 else (np.pi - roll0 if roll0 >= 0 else -np.pi - roll0)
        if i == 2:
            roll = roll - 2.0 * np.pi if roll > 0 else roll + 2.0 * np.pi  # the same rotation, the other limit side
        _arm_from_shoulder(p, roll, f, h, prev[2], cands[i])
        for j in range(5):
            within = min(max(cands[i, j], lower[j]), upper[j])
            if within != cands[i, j]:
                clipped[i] = 1.0
            cands[i, j] = within
            dist[i] += (within - prev[j]) ** 2
    # an exact solution (none clipped, away from the singularity) reaches the directions as well as any: of those,
    # the nearest. A clipped one is scored only if it is nearer still (its direction error is then needed)
    exact = -1
    for i in range(3):
        if clipped[i] == 0.0 and w >= 1.0 and (exact < 0 or dist[i] < dist[exact] - TIE_RAD):
            exact = i
    best, best_cost = exact, np.inf
    if exact >= 0:
        nearer_clipped = False
        for i in range(3):
            nearer_clipped |= clipped[i] > 0.0 and dist[i] < dist[exact] - TIE_RAD
        if not nearer_clipped:
            out[:] = cands[exact, :5]
            return False
        best_cost = _pose_error(cands[exact], u, f, h) + CONTINUITY * dist[exact]
    for i in range(3):
        if i == exact or (exact >= 0 and dist[i] >= dist[exact] - TIE_RAD):
            continue
        cost = _pose_error(cands[i], u, f, h) + CONTINUITY * dist[i]
        if cost < best_cost - TIE_RAD:
            best, best_cost = i, cost
    out[:] = cands[best, :5]
    return bool(clipped[best] > 0.0)


@compiled
def _wrap(a: float) -> float:
    """An angle in [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def arm_directions(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward kinematics of one arm: unit upper-arm, forearm and hand directions (world) from its 5 angles."""
    pitch, roll, yaw, elbow, wrist = q
    r_sr = _ry(pitch) @ _rx(roll)
    r_f = r_sr @ _rz(yaw) @ _ry(-elbow)
    r_h = r_f @ _ry(-wrist)
    return r_sr @ DOWN, r_f @ DOWN, r_h @ DOWN


class Retargeter:
    """Limb vectors (18, torso frame) -> joint targets (12,) within limits, each pose's solution near the last."""

    def __init__(self, limits: JointLimits | None = None) -> None:
        self.limits = limits or JointLimits.default()
        self._prev = np.zeros(10)  # both arms' last angles: each pose's shoulder solution is chosen near them
        self.clipped = False  # whether the last call had to clip a joint to its limits (an unreachable pose)

    @property
    def arms(self) -> np.ndarray:
        """Both arms' last angles (10,), left first: each shoulder solution is chosen near them."""
        return self._prev.copy()

    def __call__(self, features: np.ndarray, head: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Joint targets for the 18 limb-vector values (left arm first) and a (yaw, pitch) for the neck."""
        v = np.asarray(features, dtype=np.float64).reshape(2, 3, 3) @ TORSO_TO_WORLD.T  # (arm, limb, xyz) world
        q = np.zeros(len(JOINT_NAMES))
        q[:2] = head
        clipped = False
        for arm in range(2):
            sl = slice(2 + 5 * arm, 7 + 5 * arm)
            clipped |= arm_angles(v[arm, 0], v[arm, 1], v[arm, 2], self._prev[5 * arm : 5 * arm + 5],
                                  self.limits.lower[sl], self.limits.upper[sl], q[sl])
        self._prev = q[2:].copy()
        out = np.clip(q, self.limits.lower, self.limits.upper)
        self.clipped = bool(clipped or np.any(out != q))
        return out


def forward(q: np.ndarray) -> np.ndarray:
    """Limb vectors (18, torso frame) of joint angles (12,): the inverse of `Retargeter` within limits."""
    out: list[np.ndarray] = []
    for arm in range(2):
        dirs = arm_directions(q[2 + 5 * arm : 7 + 5 * arm])
        out.extend(d @ TORSO_TO_WORLD for d in dirs)  # world -> torso: M^T d, written as d @ M
    return np.concatenate(out)



def retarget_batch(features: np.ndarray, limits: JointLimits, prev: np.ndarray | None = None,
                   head: np.ndarray | None = None) -> np.ndarray:
    """`Retargeter` for many poses at once: limb vectors (N, 18) -> joint targets (N, 12) within limits, every pose
    from the same previous arm angles `prev` (10,; None: hanging) (the search's candidates; a live stream keeps its
    own with `Retargeter`)."""
    return _retarget_all(np.ascontiguousarray(features, dtype=np.float64).reshape(-1, 18), limits.lower,
                         limits.upper, np.zeros(10) if prev is None else np.ascontiguousarray(prev, dtype=np.float64),
                         np.zeros(2) if head is None else np.asarray(head, dtype=np.float64), TORSO_TO_WORLD)


@compiled
def _retarget_all(features: np.ndarray, lower: np.ndarray, upper: np.ndarray, prev: np.ndarray,
                  head: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    n = features.shape[0]
    q = np.empty((n, lower.shape[0]))
    v = np.empty((3, 3))  # one arm's upper arm, forearm and hand in the world
    cands = np.empty((3, 7))
    for i in range(n):
        q[i, 0], q[i, 1] = head[0], head[1]
        for arm in range(2):
            for limb in range(3):
                for r in range(3):
                    acc = 0.0
                    for c in range(3):
                        acc += to_world[r, c] * features[i, 9 * arm + 3 * limb + c]
                    v[limb, r] = acc
            j = 2 + 5 * arm
            _arm_angles(v[0], v[1], v[2], prev[5 * arm : 5 * arm + 5], lower[j : j + 5], upper[j : j + 5], cands,
                        q[i, j : j + 5])
        for j in range(lower.shape[0]):
            q[i, j] = min(max(q[i, j], lower[j]), upper[j])
    return q
