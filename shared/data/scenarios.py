"""The paper's three-channel sets (§3.5): operator face, audience face and operator gesture, aligned per frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.data.clip import Clip
from shared.data.synth_faces import EXPRESSION_INDEX, EXPRESSIONS, FaceSynth, Identity
from shared.data.synth_gestures import CONVERSATIONAL, GestureSynth, Segment, Subject


@dataclass
class Scene:
    """One three-channel sequence: the operator's gesture clip and both faces, frame-aligned."""

    gesture: Clip  # labels = operator gesture style per frame
    face_operator: np.ndarray  # (T, 68, 2) pixels
    face_audience: np.ndarray  # (T, 68, 2) pixels
    audience_id: np.ndarray  # (T,) which audience identity is in view
    expr_operator: np.ndarray  # (T,) EXPRESSIONS index
    expr_audience: np.ndarray  # (T,)
    part: np.ndarray  # (T,) index of the scenario's part

    @property
    def name(self) -> str:
        """The sequence's name."""
        return self.gesture.name


def _frames(durations_s: list[float], fps: float) -> np.ndarray:
    """Part index per frame for consecutive parts."""
    counts = [round(d * fps) for d in durations_s]
    return np.repeat(np.arange(len(counts)), counts)


def _scene(kind: str, k: int, rng: np.random.Generator, fps: float, part_s: tuple[float, float]) -> Scene:
    n_parts = 3 if kind == "identity" else 4
    styles = [str(s) for s in rng.choice(CONVERSATIONAL, size=n_parts, replace=False)]
    durations = [float(rng.uniform(*part_s)) for _ in range(n_parts)]
    subject = Subject.sample(rng)
    gesture = GestureSynth(fps=fps).clip([Segment(s, d) for s, d in zip(styles, durations, strict=True)], subject,
                                         rng, name=f"{kind}_{k:02d}")
    part = _frames(durations, fps)[: gesture.frames]
    part = np.pad(part, (0, gesture.frames - len(part)), mode="edge")
    operator = Identity.sample(rng)
    neutral = EXPRESSION_INDEX["neutral"]
    expressive = [i for i, e in enumerate(EXPRESSIONS) if e != "neutral"]
    if kind == "identity":
        audiences = [Identity.sample(rng) for _ in range(n_parts)]
        audience_id = part.copy()
        expr_op = np.full(len(part), neutral)
        expr_aud = np.full(len(part), neutral)
    else:
        audiences = [Identity.sample(rng)]
        audience_id = np.zeros(len(part), dtype=int)
        e_op1, e_aud1 = rng.choice(expressive), rng.choice(expressive)
        e_op2, e_aud2 = rng.choice(expressive), rng.choice(expressive)
        op_by_part = np.array([neutral, e_op1, neutral, e_op2])
        aud_by_part = np.array([neutral, neutral, e_aud1, e_aud2])
        expr_op, expr_aud = op_by_part[part], aud_by_part[part]
    faces = FaceSynth(fps=fps)
    face_op = faces.stream(operator, expr_op, rng, talking=True).landmarks
    face_aud = np.empty_like(face_op)
    for a, ident in enumerate(audiences):
        mask = audience_id == a
        stream = faces.stream(ident, expr_aud, rng, talking=False).landmarks
        face_aud[mask] = stream[mask]
    return Scene(gesture, face_op, face_aud, audience_id, expr_op, expr_aud, part)


def identity_set(seed: int = 100, n: int = 15, fps: float = 30.0, part_s: tuple[float, float] = (10.0, 14.0)
                 ) -> list[Scene]:
    """The identity set: the operator talks to three audience identities in a row, all neutral, a style each."""
    rng = np.random.default_rng(seed)
    return [_scene("identity", k, rng, fps, part_s) for k in range(n)]


def expression_set(seed: int = 200, n: int = 15, fps: float = 30.0, part_s: tuple[float, float] = (10.0, 14.0)
                   ) -> list[Scene]:
    """The expression set: one audience; both neutral, operator expressive, audience expressive, both; a style each."""
    rng = np.random.default_rng(seed)
    return [_scene("expression", k, rng, fps, part_s) for k in range(n)]


SCENARIO_SETS = {"identity": identity_set, "expression": expression_set}
