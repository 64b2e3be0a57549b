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


@dataclass
class ScenePlan:
    """What a scene is about, drawn before any motion: styles and durations, the people and their expressions.

    Realizing one plan with other random numbers gives another session of the same subject in the same situation.
    """

    kind: str
    name: str
    styles: list[str]
    durations_s: list[float]
    subject: Subject
    operator: Identity
    audiences: list[Identity]
    audience_id: np.ndarray  # (T,) which audience identity is in view
    expr_operator: np.ndarray  # (T,)
    expr_audience: np.ndarray  # (T,)
    part: np.ndarray  # (T,)


def plan_scene(kind: str, k: int, rng: np.random.Generator, fps: float, part_s: tuple[float, float]) -> ScenePlan:
    """Draw a scene's plan."""
    n_parts = 3 if kind in ("identity", "demo") else 4
    styles = [str(s) for s in rng.choice(CONVERSATIONAL, size=n_parts, replace=False)]
    if kind == "demo":  # the identity scenario whose middle part reaches to the table and across the body
        styles[1] = "reach"
    durations = [float(rng.uniform(*part_s)) for _ in range(n_parts)]
    subject = Subject.sample(rng)
    frames = round(sum(durations) * fps)
    part = _frames(durations, fps)[:frames]
    part = np.pad(part, (0, frames - len(part)), mode="edge")
    operator = Identity.sample(rng)
    neutral = EXPRESSION_INDEX["neutral"]
    expressive = [i for i, e in enumerate(EXPRESSIONS) if e != "neutral"]
    if kind in ("identity", "demo"):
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
    return ScenePlan(kind, f"{kind}_{k:02d}", styles, durations, subject, operator, audiences, audience_id, expr_op,
                     expr_aud, part)


def realize(plan: ScenePlan, rng: np.random.Generator, fps: float, name: str | None = None) -> Scene:
    """The motion and faces of a plan."""
    gesture = GestureSynth(fps=fps).clip([Segment(s, d) for s, d in zip(plan.styles, plan.durations_s, strict=True)],
                                         plan.subject, rng, name=name or plan.name)
    n = gesture.frames
    faces = FaceSynth(fps=fps)
    face_op = faces.stream(plan.operator, plan.expr_operator[:n], rng, talking=True).landmarks
    face_aud = np.empty_like(face_op)
    for a, ident in enumerate(plan.audiences):
        mask = plan.audience_id[:n] == a
        stream = faces.stream(ident, plan.expr_audience[:n], rng, talking=False).landmarks
        face_aud[mask] = stream[mask]
    return Scene(gesture, face_op, face_aud, plan.audience_id[:n], plan.expr_operator[:n], plan.expr_audience[:n],
                 plan.part[:n])


def _scenes(kind: str, seed: int, n: int, fps: float, part_s: tuple[float, float], session: int) -> list[Scene]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        plan = plan_scene(kind, k, rng, fps, part_s)
        plan.name = f"{kind}{seed}_{k:02d}"  # unique across sets: a validation set never shares a name with a test set
        first = realize(plan, rng, fps)  # session 0's motion and faces, drawn from `rng`: the next plan comes after
        if session == 0:
            out.append(first)
        else:  # another session of the same plan: its own random numbers. Session 0's are drawn all the same, so
            # that `rng` reaches the next plan where it does in session 0 (skipped, every plan after the first was
            # another one: other styles, people and expressions, no longer the same situation)
            out.append(realize(plan, np.random.default_rng([seed, k, session]), fps, f"{plan.name}_s{session}"))
    return out


def identity_set(seed: int = 100, n: int = 15, fps: float = 30.0, part_s: tuple[float, float] = (10.0, 14.0),
                 session: int = 0) -> list[Scene]:
    """The identity set: the operator talks to three audience identities in a row, all neutral, a style each.

    `session` > 0 gives other sessions of the same subjects in the same situations (new motion and faces).
    """
    return _scenes("identity", seed, n, fps, part_s, session)


def expression_set(seed: int = 200, n: int = 15, fps: float = 30.0, part_s: tuple[float, float] = (10.0, 14.0),
                   session: int = 0) -> list[Scene]:
    """The expression set: one audience; both neutral, operator expressive, audience expressive, both; a style each.

    `session` > 0 as in `identity_set`.
    """
    return _scenes("expression", seed, n, fps, part_s, session)


def demo_set(seed: int = 0, n: int = 2, fps: float = 30.0, part_s: tuple[float, float] = (8.0, 10.0),
             session: int = 0) -> list[Scene]:
    """The demo's scenario: identity scenes whose middle part reaches to the table and across the body."""
    return _scenes("demo", seed, n, fps, part_s, session)


SCENARIO_SETS = {"identity": identity_set, "expression": expression_set, "demo": demo_set}
