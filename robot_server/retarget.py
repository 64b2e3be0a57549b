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
TIE_RAD = 1e-9  # shoulder solutions whose limit excess differs by less are equal: the first is taken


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
def _excess(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """How far joint angles (5,) lie outside their limits, summed."""
    e = 0.0
    for j in range(q.shape[0]):
        e += max(lower[j] - q[j], 0.0) + max(q[j] - upper[j], 0.0)
    return e


@compiled
def arm_angles(u: np.ndarray, f: np.ndarray, h: np.ndarray, prev_yaw: float, lower: np.ndarray, upper: np.ndarray
               ) -> np.ndarray:
    """Joint angles (5,) of one arm from unit upper-arm, forearm and hand directions in the world frame.

    The shoulder's (pitch, roll) that point the upper arm along u are (p, r) and (p + pi, +-pi - r); of the three,
    the one whose whole arm breaks the joint limits (lower, upper (5,)) least is taken, the first of equals."""
    out = np.empty(5)
    _arm_angles(u, f, h, prev_yaw, lower, upper, np.empty((3, 5)), out)
    return out


@compiled
def _arm_angles(u: np.ndarray, f: np.ndarray, h: np.ndarray, prev_yaw: float, lower: np.ndarray, upper: np.ndarray,
                cands: np.ndarray, out: np.ndarray) -> None:
    """`arm_angles` into out (5,), with scratch space for the three solutions (3, 5)."""
    roll = np.arcsin(min(max(u[1], -1.0), 1.0))
    pitch = np.arctan2(-u[0], -u[2]) if np.hypot(u[0], u[2]) > 1e-6 else 0.0
    flipped = (pitch + 2.0 * np.pi) % (2.0 * np.pi) - np.pi
    _arm_from_shoulder(pitch, roll, f, h, prev_yaw, cands[0])
    _arm_from_shoulder(flipped, np.pi - roll, f, h, prev_yaw, cands[1])
    _arm_from_shoulder(flipped, -np.pi - roll, f, h, prev_yaw, cands[2])
    e0, e1, e2 = _excess(cands[0], lower, upper), _excess(cands[1], lower, upper), _excess(cands[2], lower, upper)
    least = min(e0, e1, e2)
    best = 0 if e0 <= least + TIE_RAD else (1 if e1 <= least + TIE_RAD else 2)
    out[:] = cands[best]


def arm_directions(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward kinematics of one arm: unit upper-arm, forearm and hand directions (world) from its 5 angles."""
    pitch, roll, yaw, elbow, wrist = q
    r_sr = _ry(pitch) @ _rx(roll)
    r_f = r_sr @ _rz(yaw) @ _ry(-elbow)
    r_h = r_f @ _ry(-wrist)
    return r_sr @ DOWN, r_f @ DOWN, r_h @ DOWN


class Retargeter:
    """Limb vectors (18, torso frame) -> joint targets (12,) within limits; keeps the yaw continuous."""

    def __init__(self, limits: JointLimits | None = None) -> None:
        self.limits = limits or JointLimits.default()
        self._yaw = [0.0, 0.0]
        self.clipped = False  # whether the last call had to clip a joint to its limits (an unreachable pose)

    @property
    def yaw(self) -> tuple[float, float]:
        """The arms' last shoulder yaw (used where a straight elbow leaves the yaw free)."""
        return self._yaw[0], self._yaw[1]

    def __call__(self, features: np.ndarray, head: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Joint targets for the 18 limb-vector values (left arm first) and a (yaw, pitch) for the neck."""
        v = np.asarray(features, dtype=np.float64).reshape(2, 3, 3) @ TORSO_TO_WORLD.T  # (arm, limb, xyz) world
        q = np.zeros(len(JOINT_NAMES))
        q[:2] = head
        for arm in range(2):
            sl = slice(2 + 5 * arm, 7 + 5 * arm)
            angles = arm_angles(v[arm, 0], v[arm, 1], v[arm, 2], self._yaw[arm], self.limits.lower[sl],
                                self.limits.upper[sl])
            self._yaw[arm] = float(angles[2])
            q[sl] = angles
        out = np.clip(q, self.limits.lower, self.limits.upper)
        self.clipped = bool(np.any(out != q))
        return out


def forward(q: np.ndarray) -> np.ndarray:
    """Limb vectors (18, torso frame) of joint angles (12,): the inverse of `Retargeter` within limits."""
    out: list[np.ndarray] = []
    for arm in range(2):
        dirs = arm_directions(q[2 + 5 * arm : 7 + 5 * arm])
        out.extend(d @ TORSO_TO_WORLD for d in dirs)  # world -> torso: M^T d, written as d @ M
    return np.concatenate(out)



def retarget_batch(features: np.ndarray, limits: JointLimits, prev_yaw: tuple[float, float] = (0.0, 0.0),
                   head: np.ndarray | None = None) -> np.ndarray:
    """`Retargeter` for many poses at once: limb vectors (N, 18) -> joint targets (N, 12) within limits, every pose
    from the same previous yaw (the search's candidates; a live stream keeps its yaw with `Retargeter`)."""
    return _retarget_all(np.ascontiguousarray(features, dtype=np.float64).reshape(-1, 18), limits.lower,
                         limits.upper, np.asarray(prev_yaw, dtype=np.float64),
                         np.zeros(2) if head is None else np.asarray(head, dtype=np.float64), TORSO_TO_WORLD)


@compiled
def _retarget_all(features: np.ndarray, lower: np.ndarray, upper: np.ndarray, prev_yaw: np.ndarray,
                  head: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    n = features.shape[0]
    q = np.empty((n, lower.shape[0]))
    v = np.empty((3, 3))  # one arm's upper arm, forearm and hand in the world
    cands = np.empty((3, 5))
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
            _arm_angles(v[0], v[1], v[2], prev_yaw[arm], lower[j : j + 5], upper[j : j + 5], cands, q[i, j : j + 5])
        for j in range(lower.shape[0]):
            q[i, j] = min(max(q[i, j], lower[j]), upper[j])
    return q
