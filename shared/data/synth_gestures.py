"""The built-in synthetic gesture corpus: seeded, human-proportioned upper-body gestures with style labels.

Each style gives, per arm, a wrist path relative to its shoulder (in units of the arm's reach), an elbow swivel angle
and a wrist flexion; two-link inverse kinematics turns that into elbow, wrist and hand-tip points. Styles blend into
each other with smooth cross-fades; subjects vary in size, amplitude, tempo, handedness and posture; a Kinect-like
sensor adds noise and short joint dropouts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from shared.data.clip import Clip
from shared.features import renormalize
from shared.skeleton import INDEX, JOINTS, NUM_JOINTS

STYLES: tuple[str, ...] = (
    "rest", "wave_right", "wave_left", "wave_both", "beat", "circle", "box", "ball", "zigzag",
    "point", "present", "shrug", "typing", "reach",
)  # fmt: skip
STYLE_INDEX = {name: i for i, name in enumerate(STYLES)}
# Styles a conversation uses (typing is the decoupling distractor, rest the idle state, reach the demo's test of the
# robot's safety: towards the table and across the body).
CONVERSATIONAL: tuple[str, ...] = tuple(s for s in STYLES if s not in ("rest", "typing", "reach"))


@dataclass(frozen=True)
class Subject:
    """A synthetic person: body size [m], handedness, and how they gesture."""

    height_m: float = 1.72
    arm_scale: float = 1.0  # limb lengths relative to the height's norm
    shoulder_scale: float = 1.0
    right_handed: bool = True
    amplitude: float = 1.0  # gesture size relative to the style's norm
    tempo: float = 1.0  # gesture rate relative to the style's norm
    lean_rad: float = 0.05  # forward lean of the torso
    yaw_rad: float = 0.0  # facing direction in the world
    swivel_bias_rad: float = 0.0  # elbows held out (+) or in (-)

    @property
    def upper_arm_m(self) -> float:
        """Shoulder -> elbow [m]."""
        return 0.170 * self.height_m * self.arm_scale

    @property
    def forearm_m(self) -> float:
        """Elbow -> wrist [m]."""
        return 0.150 * self.height_m * self.arm_scale

    @property
    def hand_m(self) -> float:
        """Wrist -> hand tip (the Kinect hand joint, the palm's centre) [m]."""
        return 0.045 * self.height_m * self.arm_scale

    @property
    def shoulder_width_m(self) -> float:
        """Distance between the shoulder joints [m]."""
        return 0.200 * self.height_m * self.shoulder_scale

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Subject:
        """A random adult."""
        return cls(
            height_m=float(rng.uniform(1.55, 1.92)),
            arm_scale=float(rng.normal(1.0, 0.035)),
            shoulder_scale=float(rng.normal(1.0, 0.05)),
            right_handed=bool(rng.random() < 0.85),
            amplitude=float(rng.uniform(0.8, 1.2)),
            tempo=float(rng.uniform(0.8, 1.25)),
            lean_rad=float(rng.uniform(-0.02, 0.15)),
            yaw_rad=float(rng.uniform(-0.5, 0.5)),
            swivel_bias_rad=float(rng.normal(0.0, 0.15)),
        )


@dataclass
class ArmTargets:
    """Per-arm targets over time, arms indexed 0 = left, 1 = right.

    wrist: (N, 2, 3) wrist relative to its shoulder in reach units, x lateral (outward), y up, z forward.
    swivel: (N, 2) elbow swivel [rad] about the shoulder-wrist line, 0 = elbow down.
    flex: (N, 2) wrist flexion [rad], + bends the hand up (palm side forward).
    shrug: (N,) shoulder raise [m].
    """

    wrist: np.ndarray
    swivel: np.ndarray
    flex: np.ndarray
    shrug: np.ndarray

    @classmethod
    def rest(cls, n: int) -> ArmTargets:
        """Both arms hanging relaxed."""
        wrist = np.tile(np.array([0.04, -0.94, 0.12]), (n, 2, 1))
        return cls(wrist, np.full((n, 2), 0.05), np.full((n, 2), 0.2), np.zeros(n))


StyleFn = Callable[[np.ndarray, np.random.Generator, "StyleParams"], ArmTargets]


@dataclass(frozen=True)
class StyleParams:
    """What a style function needs besides time: size, rate and which arm leads."""

    amplitude: float
    tempo: float
    dominant: int  # 1 = right arm leads, 0 = left


def _phase(t: np.ndarray, freq_hz: float, rng: np.random.Generator, wobble: float = 0.08) -> np.ndarray:
    """2*pi*f*t with slow tempo wobble, so repetitions are not clockwork."""
    dt = np.diff(t, prepend=t[0])
    drift = _smooth_noise(len(t), rng, scale=wobble, corr_frames=45)
    return np.cumsum(2 * np.pi * freq_hz * (1.0 + drift) * dt) + rng.uniform(0, 2 * np.pi)


def _smooth_noise(n: int, rng: np.random.Generator, scale: float, corr_frames: int) -> np.ndarray:
    """Low-pass Gaussian noise (n,), std about `scale`, correlated over `corr_frames`."""
    k = max(int(corr_frames), 1)
    raw = rng.normal(0.0, 1.0, n + 4 * k)
    kernel = np.exp(-0.5 * (np.arange(-2 * k, 2 * k + 1) / k) ** 2)
    smooth = np.convolve(raw, kernel / np.sqrt(np.sum(kernel**2)), mode="same")[2 * k : 2 * k + n]
    return scale * smooth


def _arm(base: ArmTargets, arm: int, wrist: np.ndarray, swivel: float | np.ndarray = 0.3,
         flex: float | np.ndarray = 0.0) -> None:
    base.wrist[:, arm] = wrist
    base.swivel[:, arm] = swivel
    base.flex[:, arm] = flex


def _wave(t: np.ndarray, rng: np.random.Generator, p: StyleParams, arms: tuple[int, ...]) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    for arm in arms:
        ph = _phase(t, 1.8 * p.tempo, rng)
        ang = 0.45 * p.amplitude * np.sin(ph)  # forearm sweep about the elbow
        elbow = np.array([0.42, 0.02, 0.22])
        wrist = elbow + 0.52 * np.stack([np.sin(ang), np.cos(ang), 0.05 + 0 * ang], axis=-1)
        _arm(out, arm, wrist, swivel=0.9, flex=0.25 * np.sin(ph + 0.6))
    return out


def _beat(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    ph = _phase(t, 1.7 * p.tempo, rng)
    stroke = np.abs(np.sin(0.5 * ph)) ** 0.6  # quick down-stroke, slower lift (baton)
    wrist = np.stack([0.12 + 0 * ph, -0.40 + 0.20 * p.amplitude * (stroke - 0.5), 0.50 + 0.03 * np.sin(ph)], axis=-1)
    _arm(out, p.dominant, wrist, swivel=0.35, flex=0.3 * stroke)
    other = np.array([0.12, -0.62, 0.38])
    _arm(out, 1 - p.dominant, other + 0.04 * p.amplitude * np.outer(stroke, [0, 1, 0]), swivel=0.3)
    return out


def _circle(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    ph = _phase(t, 0.8 * p.tempo, rng)
    r = 0.22 * p.amplitude
    wrist = np.stack([0.05 + r * np.cos(ph), -0.25 + r * np.sin(ph), 0.55 + 0.04 * np.cos(ph)], axis=-1)
    _arm(out, p.dominant, wrist, swivel=0.4)
    return out


def _rounded_square(ph: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A square outline of half-side 1 traced once per 2*pi, corners rounded."""
    u = (ph / (2 * np.pi)) % 1.0 * 4.0
    side = np.floor(u).astype(int)
    s = u - side
    s = s * s * (3 - 2 * s)  # ease along each side
    xs = np.choose(side, [-1 + 2 * s, 1 + 0 * s, 1 - 2 * s, -1 + 0 * s])
    ys = np.choose(side, [1 + 0 * s, 1 - 2 * s, -1 + 0 * s, -1 + 2 * s])
    return xs, ys


def _box(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    ph = _phase(t, 0.45 * p.tempo, rng)
    xs, ys = _rounded_square(ph)
    a = 0.16 * p.amplitude
    for arm in (0, 1):
        wrist = np.stack([-0.12 + a * xs, -0.20 + a * ys, 0.55 + 0 * xs], axis=-1)
        _arm(out, arm, wrist, swivel=0.35, flex=0.2)
    return out


def _ball(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    ph = _phase(t, 0.6 * p.tempo, rng)
    turn = 0.5 * p.amplitude * np.sin(ph)  # turning an imagined ball about the forward axis
    r = 0.18 + 0.05 * p.amplitude * np.sin(0.5 * ph) ** 2
    for arm, sign in ((0, -1.0), (1, 1.0)):
        # the hands sit on opposite sides of a ball in front of the chest (x lateral is outward per arm)
        wrist = np.stack([-0.24 + r * np.cos(turn), -0.30 + sign * r * np.sin(turn), 0.50 + 0 * ph], axis=-1)
        _arm(out, arm, wrist, swivel=0.5, flex=0.6)
    return out


def _zigzag(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    ph = _phase(t, 0.9 * p.tempo, rng, wobble=0.04)
    tri = 2 / np.pi * np.arcsin(np.sin(ph))  # lateral triangle wave
    descend = (ph / (2 * np.pi * 3.0)) % 1.0  # three strokes per descent
    wrist = np.stack([0.0 + 0.28 * p.amplitude * tri, 0.05 - 0.45 * descend, 0.55 + 0 * ph], axis=-1)
    _arm(out, p.dominant, wrist, swivel=0.35)
    return out


def _envelope(t: np.ndarray, rng: np.random.Generator, hold_s: tuple[float, float], gap_s: tuple[float, float],
              rise_s: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    """A non-periodic on/off envelope in [0, 1] with random holds, and the index of the event at each frame."""
    env = np.zeros(len(t))
    event = np.zeros(len(t), dtype=int)
    start, k = t[0] + rng.uniform(0.0, 0.5), 0
    while start < t[-1]:
        hold = rng.uniform(*hold_s)
        up = np.clip((t - start) / rise_s, 0, 1)
        down = np.clip((start + rise_s + hold + rise_s - t) / rise_s, 0, 1)
        e = np.minimum(up, down)
        e = e * e * (3 - 2 * e)
        active = e > 0
        env[active] = np.maximum(env[active], e[active])
        event[t >= start] = k
        start += 2 * rise_s + hold + rng.uniform(*gap_s)
        k += 1
    return env, event


def _point(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    env, event = _envelope(t, rng, hold_s=(0.8, 1.8), gap_s=(0.2, 0.9))
    az = rng.uniform(-0.6, 0.9, event.max() + 1)[event]  # outward (+) or across the body (-)
    el = rng.uniform(-0.35, 0.45, event.max() + 1)[event]
    reach = 0.93 * np.stack([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)], axis=-1)
    rest = out.wrist[:, p.dominant]
    mid = np.array([0.10, -0.55, 0.30])  # the arm does not drop all the way between points
    base = mid + (rest - mid) * 0.3
    wrist = base + env[:, None] * (reach - base)
    _arm(out, p.dominant, wrist, swivel=0.2 + 0.3 * (1 - env), flex=0.1)
    return out


def _present(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    env, _ = _envelope(t, rng, hold_s=(0.6, 1.4), gap_s=(0.1, 0.6), rise_s=0.6)
    a = p.amplitude
    for arm in (0, 1):
        near = np.array([0.10, -0.62, 0.32])
        far = np.array([0.22 + 0.12 * a, -0.42, 0.55 + 0.1 * a])
        _arm(out, arm, near + env[:, None] * (far - near), swivel=0.25, flex=-0.6 * env)
    return out


def _shrug(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    env, _ = _envelope(t, rng, hold_s=(0.3, 0.8), gap_s=(0.6, 1.5), rise_s=0.35)
    for arm in (0, 1):
        low = np.array([0.12, -0.80, 0.22])
        high = np.array([0.38 + 0.08 * p.amplitude, -0.50, 0.30])
        _arm(out, arm, low + env[:, None] * (high - low), swivel=0.15 + 0.5 * env, flex=-0.7 * env)
    out.shrug = 0.045 * p.amplitude * env
    return out


def _typing(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    for arm in (0, 1):
        jitter = np.stack([_smooth_noise(len(t), rng, 0.02, 3), _smooth_noise(len(t), rng, 0.012, 2),
                           _smooth_noise(len(t), rng, 0.02, 4)], axis=-1)
        drift = np.outer(_smooth_noise(len(t), rng, 0.05, 60), [1.0, 0.0, 0.4])
        wrist = np.array([-0.02, -0.58, 0.55]) + jitter + drift
        _arm(out, arm, wrist, swivel=0.35, flex=-0.15 + _smooth_noise(len(t), rng, 0.1, 3))
    return out


def _reach(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    """Reaching for something: down and forward onto the table, then across the body to the other side, in turn."""
    out = ArmTargets.rest(len(t))
    env, event = _envelope(t, rng, hold_s=(0.6, 1.2), gap_s=(0.3, 0.8), rise_s=0.5)
    table = np.array([0.10, -0.62, 0.80])  # in front, down at the table top
    across = np.array([-0.62, -0.40, 0.38])  # the hand in front of the chest, past the body's midline
    target = np.where((event % 2 == 0)[:, None], table, across) * np.array([1.0, 1.0, p.amplitude])
    rest = out.wrist[:, p.dominant]
    _arm(out, p.dominant, rest + env[:, None] * (target - rest), swivel=0.25, flex=-0.2 * env)
    return out


def _rest(t: np.ndarray, rng: np.random.Generator, p: StyleParams) -> ArmTargets:
    out = ArmTargets.rest(len(t))
    for arm in (0, 1):
        out.wrist[:, arm, 2] += _smooth_noise(len(t), rng, 0.02, 60)
        out.wrist[:, arm, 0] += _smooth_noise(len(t), rng, 0.01, 60)
    return out


STYLE_FUNCTIONS: dict[str, StyleFn] = {
    "rest": _rest,
    "wave_right": lambda t, rng, p: _wave(t, rng, p, (1,)),
    "wave_left": lambda t, rng, p: _wave(t, rng, p, (0,)),
    "wave_both": lambda t, rng, p: _wave(t, rng, p, (0, 1)),
    "beat": _beat,
    "circle": _circle,
    "box": _box,
    "ball": _ball,
    "zigzag": _zigzag,
    "point": _point,
    "present": _present,
    "shrug": _shrug,
    "typing": _typing,
    "reach": _reach,
}
assert set(STYLE_FUNCTIONS) == set(STYLES)


def _two_link_ik(shoulder: np.ndarray, wrist: np.ndarray, a: float, b: float, swivel: np.ndarray,
                 outward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elbow (N, 3) for a shoulder -> wrist reach with link lengths a, b; the wrist is pulled into reach.

    The swivel angle turns the elbow about the shoulder-wrist line from "down" towards `outward` (N, 3).
    """
    d_vec = wrist - shoulder
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    d_clamped = np.clip(d, abs(a - b) + 1e-3, a + b - 1e-3)
    n = d_vec / np.maximum(d, 1e-9)
    wrist = shoulder + n * d_clamped
    along = (a**2 - b**2 + d_clamped**2) / (2 * d_clamped)
    radius = np.sqrt(np.maximum(a**2 - along**2, 0.0))
    down = np.array([0.0, -1.0, 0.0]) + n * n[:, 1:2]  # "down" projected off the reach line
    down_norm = np.linalg.norm(down, axis=-1, keepdims=True)
    # reaching straight down or up: fall back on the outward direction
    fallback = outward - n * np.sum(outward * n, axis=-1, keepdims=True)
    down = np.where(down_norm > 1e-3, down / np.maximum(down_norm, 1e-9), fallback)
    down /= np.linalg.norm(down, axis=-1, keepdims=True)
    side = np.cross(n, down)
    side *= np.sign(np.sum(side * outward, axis=-1, keepdims=True) + 1e-12)  # the swivel turns outward
    elbow = shoulder + n * along + radius * (np.cos(swivel)[:, None] * down + np.sin(swivel)[:, None] * side)
    return elbow, wrist


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def body_points(targets: ArmTargets, subject: Subject, rng: np.random.Generator) -> np.ndarray:
    """Canonical joints (N, 20, 3) in the body frame (x right, y up, z forward, origin at the shoulder centre)."""
    n = len(targets.shrug)
    h = subject.height_m
    out = np.zeros((n, NUM_JOINTS, 3))
    half = 0.5 * subject.shoulder_width_m
    breath = 0.004 * np.sin(2 * np.pi * 0.25 * np.arange(n) / 30.0 + rng.uniform(0, 6.3))
    fixed = {
        "HipCenter": (0.0, -0.29 * h, 0.0), "Spine": (0.0, -0.17 * h, 0.015), "ShoulderCenter": (0.0, 0.02 * h, 0.0),
        "Head": (0.0, 0.10 * h, 0.02),
        "HipLeft": (-0.055 * h, -0.31 * h, 0.0), "KneeLeft": (-0.06 * h, -0.55 * h, 0.02),
        "AnkleLeft": (-0.06 * h, -0.79 * h, -0.01), "FootLeft": (-0.07 * h, -0.81 * h, 0.08),
        "HipRight": (0.055 * h, -0.31 * h, 0.0), "KneeRight": (0.06 * h, -0.55 * h, 0.02),
        "AnkleRight": (0.06 * h, -0.79 * h, -0.01), "FootRight": (0.07 * h, -0.81 * h, 0.08),
    }  # fmt: skip
    for name, xyz in fixed.items():
        out[:, INDEX[name]] = xyz
    out[:, INDEX["Head"], 1] += breath
    a, b, hand = subject.upper_arm_m, subject.forearm_m, subject.hand_m
    reach = a + b
    for arm, (side, sign) in enumerate((("Left", -1.0), ("Right", 1.0))):
        shoulder = np.zeros((n, 3))
        shoulder[:, 0] = sign * half
        shoulder[:, 1] = targets.shrug + breath
        local = targets.wrist[:, arm] * reach
        wrist_target = shoulder + local * np.array([sign, 1.0, 1.0])
        outward = np.tile(np.array([sign, 0.0, 0.0]), (n, 1))
        swivel = targets.swivel[:, arm] + subject.swivel_bias_rad
        elbow, wrist = _two_link_ik(shoulder, wrist_target, a, b, swivel, outward)
        fore = (wrist - elbow) / b
        # the wrist bends the hand about the axis across the forearm (towards the palm's side)
        across = np.cross(fore, np.array([0.0, 1.0, 0.0]) + 1e-6)
        across /= np.maximum(np.linalg.norm(across, axis=-1, keepdims=True), 1e-9)
        up_perp = np.cross(across, fore)
        flex = targets.flex[:, arm][:, None]
        hand_dir = np.cos(flex) * fore + np.sin(flex) * up_perp
        out[:, INDEX[f"Shoulder{side}"]] = shoulder
        out[:, INDEX[f"Elbow{side}"]] = elbow
        out[:, INDEX[f"Wrist{side}"]] = wrist
        out[:, INDEX[f"Hand{side}"]] = wrist + hand * hand_dir
    return out


@dataclass(frozen=True)
class SensorModel:
    """Kinect-like measurement: white noise [m] and short dropouts where a joint holds its last value."""

    noise_m: float = 0.004
    dropout_per_s: float = 0.15  # dropout events per joint and second (arm joints)
    dropout_frames: tuple[int, int] = (2, 8)

    def apply(self, joints: np.ndarray, fps: float, rng: np.random.Generator) -> np.ndarray:
        """Noisy copy of joints (N, 20, 3)."""
        out = joints + rng.normal(0.0, self.noise_m, joints.shape)
        arm_joints = [INDEX[n] for n in JOINTS[5:8] + JOINTS[9:12]]
        for j in arm_joints:
            events = rng.poisson(self.dropout_per_s * len(joints) / fps)
            for start in rng.integers(1, max(len(joints) - 1, 2), size=events):
                stop = min(start + int(rng.integers(*self.dropout_frames)), len(joints))
                out[start:stop, j] = out[start - 1, j]
        return out


@dataclass(frozen=True)
class Segment:
    """One stretch of a single style [s]."""

    style: str
    duration_s: float


def blend_weights(segments: list[Segment], t: np.ndarray, transition_s: float) -> np.ndarray:
    """Cross-fade weights (N, S) of the segments, smooth (C1) around each boundary, summing to 1."""
    ends = np.cumsum([s.duration_s for s in segments])
    starts = ends - np.array([s.duration_s for s in segments])
    w = np.zeros((len(t), len(segments)))
    for k in range(len(segments)):
        lo = np.clip((t - starts[k]) / transition_s + 0.5, 0, 1) if k > 0 else np.ones_like(t)
        hi = np.clip((ends[k] - t) / transition_s + 0.5, 0, 1) if k < len(segments) - 1 else np.ones_like(t)
        e = np.minimum(lo, hi)
        w[:, k] = e * e * (3 - 2 * e)
    return w / np.maximum(w.sum(axis=1, keepdims=True), 1e-9)


@dataclass(frozen=True)
class GestureSynth:
    """Generator of synthetic gesture clips."""

    fps: float = 30.0
    transition_s: float = 0.8
    sensor: SensorModel = field(default_factory=SensorModel)

    def clip(self, segments: list[Segment], subject: Subject, rng: np.random.Generator, name: str = "synthetic",
             noisy: bool = True) -> Clip:
        """A clip that plays the segments in order with smooth transitions, labelled per frame."""
        total_s = sum(s.duration_s for s in segments)
        n = round(total_s * self.fps)
        t = np.arange(n) / self.fps
        weights = blend_weights(segments, t, self.transition_s)
        params = StyleParams(subject.amplitude, subject.tempo, 1 if subject.right_handed else 0)
        blended = ArmTargets(np.zeros((n, 2, 3)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n))
        for k, seg in enumerate(segments):
            if seg.style not in STYLE_FUNCTIONS:
                raise KeyError(f"unknown style {seg.style!r}; known: {list(STYLES)}")
            tg = STYLE_FUNCTIONS[seg.style](t, rng, params)
            w = weights[:, k]
            blended.wrist += w[:, None, None] * tg.wrist
            blended.swivel += w[:, None] * tg.swivel
            blended.flex += w[:, None] * tg.flex
            blended.shrug += w * tg.shrug
        # idiosyncratic slow deviations, per arm and axis
        for arm in (0, 1):
            for ax in range(3):
                blended.wrist[:, arm, ax] += _smooth_noise(n, rng, 0.015, 20)
        body = body_points(blended, subject, rng)
        world = self._to_world(body, subject, rng)
        meta: dict[str, object] = {"subject": subject.__dict__, "segments": [(s.style, s.duration_s) for s in segments]}
        if noisy:
            meta["clean_joints"] = world.astype(np.float64)  # the motion under the sensor model: a noise-free truth
            world = self.sensor.apply(world, self.fps, rng)
        labels = np.array([STYLE_INDEX[segments[k].style] for k in weights.argmax(axis=1)])
        return Clip(name, world.astype(np.float64), self.fps, "synthetic", None, labels, STYLES, meta)

    def _to_world(self, body: np.ndarray, subject: Subject, rng: np.random.Generator) -> np.ndarray:
        """Place the body in a Y-up, right-handed world, facing +Z, with slow torso sway."""
        n = len(body)
        flip = np.diag([-1.0, 1.0, 1.0])  # the body frame is left-handed: its x (right) is the world's -X
        sway_yaw = _smooth_noise(n, rng, 0.03, 40)
        sway_lean = _smooth_noise(n, rng, 0.02, 40)
        out = np.empty_like(body)
        origin = np.array([rng.uniform(-0.3, 0.3), 0.82 * subject.height_m, rng.uniform(1.8, 2.6)])
        for i in range(n):
            r = _rot_y(subject.yaw_rad + sway_yaw[i]) @ _rot_x(subject.lean_rad + sway_lean[i]) @ flip
            out[i] = body[i] @ r.T + origin
        return out


def random_segments(rng: np.random.Generator, n_segments: int, styles: tuple[str, ...] = CONVERSATIONAL,
                    duration_s: tuple[float, float] = (4.0, 8.0)) -> list[Segment]:
    """Segments of random styles (no style twice in a row)."""
    out: list[Segment] = []
    for _ in range(n_segments):
        choices = [s for s in styles if not out or s != out[-1].style]
        out.append(Segment(str(rng.choice(choices)), float(rng.uniform(*duration_s))))
    return out


def gesture_corpus(seed: int = 0, n_clips: int = 24, segments_per_clip: int = 6, fps: float = 30.0,
                   noisy: bool = True) -> list[Clip]:
    """The built-in gesture corpus: every style, many subjects, idle and typing included; `noisy` adds the sensor."""
    rng = np.random.default_rng(seed)
    synth = GestureSynth(fps=fps)
    clips = []
    for k in range(n_clips):
        subject = Subject.sample(rng)
        # each clip starts from rest and visits a shuffled run of styles, so every style appears often
        styles = [STYLES[(k * segments_per_clip + j) % len(STYLES)] for j in range(segments_per_clip)]
        order = rng.permutation(styles)
        segments = [Segment("rest", float(rng.uniform(1.5, 3.0)))] + [
            Segment(str(s), float(rng.uniform(4.0, 8.0))) for s in order
        ]
        clips.append(synth.clip(segments, subject, rng, name=f"synthetic_{seed}_{k:03d}", noisy=noisy))
    return clips


def rest_pose(seed: int = 0) -> np.ndarray:
    """The rest pose as raw limb vectors (18,): arms hanging relaxed. The robot's rest, and where the operator's
    tracker puts an arm it no longer sees."""
    clip = GestureSynth().clip([Segment("rest", 1.0)], Subject(), np.random.default_rng(seed), noisy=False)
    return renormalize(clip.features().mean(axis=0))
