"""Analytic retargeting from the six limb vectors to the PLBM bot's joint angles, and its forward kinematics.

Torso frame (features): x right, y up, z forward. Robot world: x forward, y the robot's left, z up. Each arm is
shoulder pitch (about y) -> roll (about x) -> yaw (about the upper arm) -> elbow (about -y) -> wrist (about -y);
at zero every link points straight down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

    @classmethod
    def default(cls) -> JointLimits:
        """The limits written in plbm_bot.xml."""
        arm_l = [(-3.0, 1.0), (-0.8, 2.8), (-2.8, 2.8), (0.0, 2.6), (-1.2, 1.2)]
        arm_r = [(-3.0, 1.0), (-2.8, 0.8), (-2.8, 2.8), (0.0, 2.6), (-1.2, 1.2)]
        lim = np.array([(-1.2, 1.2), (-0.5, 0.6), *arm_l, *arm_r])
        return cls(lim[:, 0], lim[:, 1])


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def shoulder_solutions(u: np.ndarray) -> list[tuple[float, float]]:
    """The (pitch, roll) pairs that point the upper arm along u: (p, r) and (p + pi, +-pi - r)."""
    roll = float(np.arcsin(np.clip(u[1], -1.0, 1.0)))
    pitch = float(np.arctan2(-u[0], -u[2])) if np.hypot(u[0], u[2]) > 1e-6 else 0.0
    flipped = _wrap(pitch + np.pi)
    return [(pitch, roll), (flipped, np.pi - roll), (flipped, -np.pi - roll)]


def _arm_from_shoulder(pitch: float, roll: float, f: np.ndarray, h: np.ndarray, prev_yaw: float) -> np.ndarray:
    r_sr = _ry(pitch) @ _rx(roll)
    f_loc = r_sr.T @ f
    elbow = float(np.arccos(np.clip(-f_loc[2], -1.0, 1.0)))
    yaw = float(np.arctan2(f_loc[1], f_loc[0])) if np.sin(elbow) > 0.05 else prev_yaw
    r_f = r_sr @ _rz(yaw) @ _ry(-elbow)
    h_loc = r_f.T @ h
    wrist = float(np.arctan2(h_loc[0], -h_loc[2]))
    return np.array([pitch, roll, yaw, elbow, wrist])


def arm_angles(u: np.ndarray, f: np.ndarray, h: np.ndarray, prev_yaw: float = 0.0,
               lower: np.ndarray | None = None, upper: np.ndarray | None = None) -> np.ndarray:
    """Joint angles (5,) of one arm from unit upper-arm, forearm and hand directions in the world frame.

    Of the shoulder's solutions, the one whose whole arm breaks the joint limits least is taken.
    """
    candidates = [_arm_from_shoulder(p, r, f, h, prev_yaw) for p, r in shoulder_solutions(u)]
    if lower is None or upper is None:
        return candidates[0]
    excess = [float(np.sum(np.maximum(lower - q, 0) + np.maximum(q - upper, 0))) for q in candidates]
    return candidates[next(i for i, e in enumerate(excess) if e <= min(excess) + TIE_RAD)]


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



def _local_angles(cp: np.ndarray, sp: np.ndarray, cr: np.ndarray, sr: np.ndarray, f: np.ndarray, h: np.ndarray,
                  prev_yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Yaw, elbow and wrist (N,) of `_arm_from_shoulder`, written out for arrays: the shoulder rotation Ry(p) Rx(r)
    given by cosines and sines (N,), forearm and hand directions (N, 3)."""

    def to_shoulder(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # (Ry(p) Rx(r))^T v
        g0, g1, g2 = cp * v[:, 0] - sp * v[:, 2], v[:, 1], sp * v[:, 0] + cp * v[:, 2]
        return g0, cr * g1 + sr * g2, -sr * g1 + cr * g2

    f0, f1, f2 = to_shoulder(f)
    elbow = np.arccos(np.clip(-f2, -1.0, 1.0))
    yaw = np.where(np.sin(elbow) > 0.05, np.arctan2(f1, f0), prev_yaw)
    k0, k1, k2 = to_shoulder(h)
    cy, sy = np.cos(yaw), np.sin(yaw)
    m0, m2 = cy * k0 + sy * k1, k2  # Rz(yaw)^T k (its y part does not reach the wrist angle)
    ce, se = np.cos(elbow), np.sin(elbow)
    wrist = np.arctan2(ce * m0 + se * m2, -(-se * m0 + ce * m2))  # Ry(-elbow)^T m
    return yaw, elbow, wrist


def retarget_batch(features: np.ndarray, limits: JointLimits, prev_yaw: tuple[float, float] = (0.0, 0.0),
                   head: np.ndarray | None = None) -> np.ndarray:
    """`Retargeter` for many poses at once: limb vectors (N, 18) -> joint targets (N, 12) within limits, every pose
    from the same previous yaw (the search's candidates; a live stream keeps its yaw with `Retargeter`)."""
    v = np.asarray(features, dtype=np.float64).reshape(-1, 2, 3, 3) @ TORSO_TO_WORLD.T
    n = len(v)
    q = np.zeros((n, len(JOINT_NAMES)))
    if head is not None:
        q[:, :2] = head
    for arm in range(2):
        sl = slice(2 + 5 * arm, 7 + 5 * arm)
        u, f, h = v[:, arm, 0], v[:, arm, 1], v[:, arm, 2]
        roll = np.arcsin(np.clip(u[:, 1], -1.0, 1.0))
        pitch = np.where(np.hypot(u[:, 0], u[:, 2]) > 1e-6, np.arctan2(-u[:, 0], -u[:, 2]), 0.0)
        flipped = (pitch + 2 * np.pi) % (2 * np.pi) - np.pi
        cp, sp, cr, sr = np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
        direct = _local_angles(cp, sp, cr, sr, f, h, prev_yaw[arm])
        # (p + pi, pi - r) and (p + pi, -pi - r) are one rotation: cos and sin of both flip but sin(roll)
        turned = _local_angles(-cp, -sp, -cr, sr, f, h, prev_yaw[arm])
        cands = np.stack([np.stack([pitch, roll, *direct], -1), np.stack([flipped, np.pi - roll, *turned], -1),
                          np.stack([flipped, -np.pi - roll, *turned], -1)])  # (3, N, 5)
        lo, hi = limits.lower[sl], limits.upper[sl]
        excess = np.sum(np.maximum(lo - cands, 0) + np.maximum(cands - hi, 0), axis=-1)  # (3, N)
        first = np.argmax(excess <= excess.min(axis=0) + TIE_RAD, axis=0)  # the first of equals, as `arm_angles`
        q[:, sl] = cands[first, np.arange(n)]
    return np.clip(q, limits.lower, limits.upper)
