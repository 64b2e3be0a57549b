"""What the paper's experiments (§4.2-4.4) share: the test and validation sequences, the signals A-E and the
baselines, the scores, statistics and the output files. Every PLBM signal comes from the same brain code the live
server runs."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments.tuning import Tuned
from robot_server.brain import Brain, StyleInput
from robot_server.pipeline import Pipeline, PipelineConfig
from robot_server.sim import Execution
from shared.associator import Associator, AssociatorConfig
from shared.boundary import DEFAULT_BOUNDARY, UNBOUNDED, Box
from shared.data.load import expand_paths, load_clips
from shared.data.scenarios import Scene, expression_set, identity_set
from shared.data.splits import split_of
from shared.errors import ConfigError
from shared.face_features import face_features
from shared.metrics import jerk_index, lag_frames, mse, mse_dtw, smoothness
from shared.models.bundle import Models
from shared.policies import HoldLastPose, LinearExtrapolation, RedundantPlayout

STATS = ("min", "q1", "median", "q3", "max")
VALIDATION_SEED_OFFSET = 1000  # the synthetic validation sets: seeds 1100 and 1200 against the test sets' 100 and 200


@dataclass
class Sequence:
    """One sequence with everything the signals need: raw features, styles, faces (when it has them)."""

    name: str
    features: np.ndarray  # (T, 18) raw limb vectors: signal A before standardization
    z_g: np.ndarray  # (T, Nz) the operator's styles, frame by frame
    z_f: np.ndarray | None  # (T, Nf) operator face styles
    z_a: np.ndarray | None  # (T, Nf) audience face styles
    clean: np.ndarray | None = None  # (T, 18) the noise-free motion, where the data knows it (synthetic)
    source: str = "synthetic"  # the file it came from, or how it was generated

    def trimmed(self, frames: int) -> Sequence:
        """The first `frames` frames."""
        def cut(x: np.ndarray | None) -> np.ndarray | None:
            return None if x is None else x[:frames]

        return Sequence(self.name, self.features[:frames], self.z_g[:frames], cut(self.z_f), cut(self.z_a),
                        cut(self.clean), self.source)


def scene_sequence(models: Models, s: Scene, source: str) -> Sequence:
    """A three-channel synthetic scene as a sequence, with its noise-free truth."""
    f = s.gesture.features()
    return Sequence(s.name, f, models.gesture_encoder.encode_sequence(f),
                    models.face_encoder.encode_sequence(face_features(s.face_operator)),
                    models.face_encoder.encode_sequence(face_features(s.face_audience)),
                    s.gesture.clean_features(), source)


def synthetic_sequences(models: Models, n: int = 15, seed: int = 0, session: int = 0) -> list[Sequence]:
    """The paper's test sequences: the identity and expression sets ((n + 1) // 2 + n // 2), seeds seed + 100/200.

    `session` > 0: other sessions of the same subjects in the same situations.
    """
    n_id = (n + 1) // 2
    out = [scene_sequence(models, s, f"identity set, seed {seed + 100}, session {session}")
           for s in identity_set(seed + 100, n_id, session=session)]
    out += [scene_sequence(models, s, f"expression set, seed {seed + 200}, session {session}")
            for s in expression_set(seed + 200, n - n_id, session=session)]
    return out


def clip_sequences(models: Models, paths: list[Path], max_sequences: int | None = None) -> list[Sequence]:
    """Every clip in `paths` (files or folders) as a sequence without faces, or the first `max_sequences`."""
    out = []
    for path in expand_paths(list(paths)):
        for c in load_clips([path], fps=30.0):
            f = c.features()
            out.append(Sequence(c.name, f, models.gesture_encoder.encode_sequence(f), None, None,
                                c.clean_features(), str(path)))
    return out if max_sequences is None else out[:max_sequences]


def paper_sequences(models: Models, data: list[Path] | None = None, max_sequences: int | None = None,
                    seconds: float | None = None, seed: int = 0) -> list[Sequence]:
    """The test sequences: every clip of `data`, or the 15 synthetic test sequences; `seconds` trims them."""
    if data:
        out = clip_sequences(models, data, max_sequences)
    else:
        out = synthetic_sequences(models, 15 if max_sequences is None else max_sequences, seed)
    return out if seconds is None else [s.trimmed(int(seconds * 30)) for s in out]


def validation_sequences(models: Models, data: list[Path] | None, seed: int = 0, n: int = 6,
                         seconds: float | None = None) -> list[Sequence]:
    """The clips every choice is made on: `data`, or synthetic validation sets disjoint from the test sets."""
    seqs = clip_sequences(models, data) if data else synthetic_sequences(models, n, seed + VALIDATION_SEED_OFFSET)
    return seqs if seconds is None else [s.trimmed(int(seconds * 30)) for s in seqs]


def split_report(models: Models, test: list[Sequence], validation: list[Sequence]) -> dict[str, Any]:
    """Which split each clip is in, and whether the test clips are unseen; a test clip tuned on is refused."""
    overlap = {s.name for s in test} & {s.name for s in validation}
    if overlap:
        raise ConfigError(f"clips are both test and validation: {sorted(overlap)}; tune on other clips")
    seen = set(models.decoder.meta.get("validation_takes", []))
    trained = [s.name for s in test if split_of(s.name) == "train" or s.name in seen]
    return {"test": [{"name": s.name, "source": s.source} for s in test],
            "validation": [{"name": s.name, "source": s.source} for s in validation],
            "test_clips_the_models_saw": trained, "test_unseen": not trained}


@dataclass
class PipelineRun:
    """What the robot's pipeline commanded over a sequence, before and after its reactive clamp."""

    poses: np.ndarray  # (T, 18) raw limb vectors after the clamp: the command
    pre_clamp: np.ndarray  # (T, 18) the same before the clamp
    clamped: np.ndarray  # (T,) whether the clamp changed the command
    q: np.ndarray  # (T, 12) the joint targets sent to the robot
    pipeline: Pipeline
    execution: Execution | None = None  # the robot run beside the pipeline, when its last line is on

    @property
    def brain(self) -> Brain:
        """The pipeline's brain (its counters and search times)."""
        return self.pipeline.brain


def run_pipeline(models: Models, seq: Sequence, received: np.ndarray, cfg: PipelineConfig,
                 associator: Associator | None = None, boundary: Box = DEFAULT_BOUNDARY) -> PipelineRun:
    """Run the live robot's pipeline over a sequence: frame t arrives when received[t]. With the last line on, the
    MuJoCo robot runs beside it, as live: the last line checks from the joints it measures."""
    p = models.decoder.config.context_frames
    pipe = Pipeline(models, associator or new_associator(seq), cfg, boundary)
    pipe.start(seq.features[:p], seq.z_g[p - 1])
    run = Execution(pipe.joints.safety.last, cfg.robot, cfg.tick_hz) if pipe.guard is not None else None

    def command(q: np.ndarray) -> np.ndarray:
        if run is not None:
            run.step(q)
        return q

    def measured() -> np.ndarray | None:
        return None if run is None else run.measured

    first = [pipe.brain.clamp(seq.features[t]) for t in range(p)]  # the boundary condition, inside the boundary too
    poses, pre, clamped = [f[0] for f in first], list(seq.features[:p]), [f[1] for f in first]
    q = [command(pipe.joints(f[0], measured=measured())) for f in first]
    for t in range(p, len(seq.features)):
        frame = (StyleInput(seq.z_g[t], None if seq.z_f is None else seq.z_f[t], pose=seq.features[t])
                 if received[t] else None)
        out = pipe.step(frame, None if seq.z_a is None else seq.z_a[t], measured())
        poses.append(out.brain.pose)
        pre.append(out.brain.pre_clamp if out.brain.pre_clamp is not None else out.brain.pose)
        clamped.append(out.brain.clamped)
        q.append(command(out.q))
    return PipelineRun(np.asarray(poses), np.asarray(pre), np.asarray(clamped), np.asarray(q), pipe, run)


def new_associator(seq: Sequence) -> Associator:
    """An empty associator sized for the sequence's channels."""
    nf = 16 if seq.z_f is None else seq.z_f.shape[1]
    na = 16 if seq.z_a is None else seq.z_a.shape[1]
    return Associator(AssociatorConfig(sizes=(nf, na, seq.z_g.shape[1])))


def learned_associator(seq: Sequence) -> Associator:
    """The associator after learning the whole sequence once: an upper bound, not what a live robot knows."""
    assert seq.z_f is not None and seq.z_a is not None, "the associator needs faces"
    a = new_associator(seq)
    for t in range(len(seq.z_g)):
        a.learn([seq.z_f[t], seq.z_a[t], seq.z_g[t]])
    return a


SIGNALS = ("A", "B", "C", "D", "E", "extrapolate", "kalman", "E_1euro", "E_buffered", "anchored")
POSE_SIGNALS = ("E", "extrapolate", "kalman", "E_1euro", "E_buffered")
NO_LOSS = PipelineConfig.offline()
# C the way the live robot learns: online, from the frames received (and coupled) before each tick; every lost
# frame is filled by the recall
ONLINE_RECALL = PipelineConfig.offline(learn=True, hold_s=0.0)
ANCHORED = PipelineConfig.offline(mode="anchored")  # re-anchored on every received pose, the last style through losses


def pose_signals(seq: Sequence, received: np.ndarray, tuned: Tuned) -> dict[str, np.ndarray]:
    """The pose-streaming baselines (raw limb vectors) for one reception mask."""
    x0 = seq.features[0]
    return {"E": HoldLastPose(x0).run(seq.features, received),
            "extrapolate": LinearExtrapolation(x0).run(seq.features, received),
            "kalman": tuned.kalman_policy(x0).run(seq.features, received),
            "E_1euro": tuned.one_euro_policy(x0).run(seq.features, received),
            "E_buffered": RedundantPlayout(x0, redundancy=3, delay_frames=1).run(seq.features, received)}


def dropout_signals(models: Models, seq: Sequence, received: np.ndarray, tuned: Tuned, b: np.ndarray | None = None
                    ) -> dict[str, np.ndarray]:
    """Signals A-E and the pose baselines (raw limb vectors) for one reception mask (DESIGN §5).

    The dropout experiment has no boundary (the paper's §4.3): the safety clamp must not shape B, C or D.
    `b` is signal B when already computed (it does not depend on the mask).
    """
    everything = np.ones(len(received), dtype=bool)
    out = {"A": seq.features,
           "B": b if b is not None else run_pipeline(models, seq, everything, NO_LOSS, boundary=UNBOUNDED).poses,
           "D": run_pipeline(models, seq, received, NO_LOSS, boundary=UNBOUNDED).poses}
    if seq.z_f is not None:
        out["C"] = run_pipeline(models, seq, received, ONLINE_RECALL, boundary=UNBOUNDED).poses
    if models.anchored is not None:
        out["anchored"] = run_pipeline(models, seq, received, ANCHORED, boundary=UNBOUNDED).poses
    return out | pose_signals(seq, received, tuned)


def score(signal: np.ndarray, truth: np.ndarray, models: Models, clean: np.ndarray | None = None,
          band_frames: int = 25) -> dict[str, float]:
    """Raw MSE (primary), DTW-MSE and lag against the truth, the jerk index on standardized signals, LDLJ and SPARC
    of the wrists; and MSE against the noise-free truth where there is one."""
    std = models.decoder.pose_std
    s, a = std.apply(signal), std.apply(truth)
    out = {"mse": mse(s, a), "mse_dtw": mse_dtw(s, a, band_frames), "lag_frames": float(lag_frames(s, a, band_frames)),
           "jerk": jerk_index(s), **smoothness(signal, 30.0)}
    if clean is not None:
        out["mse_clean"] = mse(s, std.apply(clean))
    return out


def five_numbers(values: list[float]) -> dict[str, float]:
    """min, quartiles, median, max."""
    v = np.asarray(values, dtype=np.float64)
    q = np.percentile(v, [0, 25, 50, 75, 100])
    return {k: round(float(x), 6) for k, x in zip(STATS, q, strict=True)}


def write_outputs(out: Path, name: str, result: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Write `<name>.csv` (one row per run) and `<name>.json` (the result, with the paths of every file)."""
    out.mkdir(parents=True, exist_ok=True)
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with (out / f"{name}.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    result["files"] = {**result.get("files", {}), "json": str(out / f"{name}.json"), "csv": str(out / f"{name}.csv")}
    (out / f"{name}.json").write_text(json.dumps(result, indent=2))
    return result
