"""What the robot executes, by decoding mode and loss: the live robot's whole pipeline (the watchdog, the search, the
relaxation, the clamp, retargeting, the joint and velocity limits, the last line) with the MuJoCo robot run beside it,
on clips whose frames arrive per the dropout experiment's seeded Bernoulli masks. The executed limb vectors are
scored against the operator's (raw MSE first, its lag, its jerk), and collisions and contacts are counted on the
motion executed. Beside the two modes, the pose-streaming baseline the same way (`kalman_clamp`): the Kalman filter
tuned on the validation clips, on the received poses, through the reactive clamp and the same joint command and last
line.

This is the figure that chooses the live robot's default mode: the command's figures (`plbm-lab dropout`) leave out
what the safety and the robot's own limits do to each mode's motion."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from experiments.collision import joint_targets, reactive_clamp
from experiments.dropout import reception_mask, tune_on
from experiments.paper import Sequence, five_numbers, run_pipeline, split_report, write_outputs
from robot_server.pipeline import DecodingConfig, PipelineConfig
from robot_server.sim import Execution
from shared.boundary import DEFAULT_BOUNDARY
from shared.metrics import collision_points, jerk_index, lag_frames, mse
from shared.models.bundle import Models
from shared.process import freeze_heap
from shared.search import SearchConfig

MODES = ("style", "anchored")
SIGNALS = (*MODES, "kalman_clamp")
P_CONNECT = (1.0, 0.7, 0.5, 0.3)
METRICS = ("executed_mse", "executed_mse_clean", "executed_lag_frames", "executed_jerk", "command_mse", "command_jerk",
           "truth_jerk", "guard_ticks", "executed_collision_points", "contacts_table", "contacts_audience",
           "contacts_self")
SAFETY = ("executed_collision_points", "contacts_table", "contacts_audience", "contacts_self")


def executed_figures(truth: np.ndarray, command: np.ndarray, execution: Execution, start: int, guard_ticks: int,
                     models: Models, clean: np.ndarray | None = None) -> dict[str, float]:
    """The executed motion against the operator's from `start` (raw MSE, lag, jerk; against the noise-free motion
    too where the data knows it), the command's MSE and jerk, and the collisions and contacts of the executed
    motion."""
    std = models.decoder.pose_std
    t, ex, cmd = std.apply(truth[start:]), std.apply(execution.executed[start:]), std.apply(command[start:])
    extra = {} if clean is None else {"executed_mse_clean": mse(ex, std.apply(clean[start:]))}
    return {"executed_mse": mse(ex, t), **extra, "executed_lag_frames": float(lag_frames(ex, t)),
            "executed_jerk": jerk_index(ex), "command_mse": mse(cmd, t), "command_jerk": jerk_index(cmd),
            "truth_jerk": jerk_index(t),
            "guard_ticks": float(guard_ticks),
            "executed_collision_points": float(collision_points(execution.executed[start:], DEFAULT_BOUNDARY)),
            **{f"contacts_{k}": float(v) for k, v in execution.robot.contacts.as_dict().items()}}


def follow_signals(models: Models, seq: Sequence, received: np.ndarray, tuned: Any, seed: int,
                   search: SearchConfig | None = None) -> dict[str, dict[str, float]]:
    """Each mode through the live pipeline, and the tuned Kalman filter through the clamp and the joint command."""
    start = models.decoder.config.context_frames
    out = {}
    for mode in MODES:
        if mode == "anchored" and models.anchored is None:
            continue
        cfg = PipelineConfig(seed=seed, decoder=DecodingConfig(mode),  # type: ignore[arg-type]
                             search=search or SearchConfig())
        run = run_pipeline(models, seq, received, cfg)
        assert run.execution is not None and run.pipeline.guard is not None
        out[mode] = executed_figures(seq.features, run.poses, run.execution, start, run.pipeline.guard.cut, models,
                                     seq.clean)
    filtered = tuned.kalman_policy(seq.features[0]).run(seq.features, received)
    clamped, _ = reactive_clamp(filtered)
    _, cut, execution = joint_targets(clamped, PipelineConfig(), DEFAULT_BOUNDARY)
    assert execution is not None
    out["kalman_clamp"] = executed_figures(seq.features, clamped, execution, start, cut, models, seq.clean)
    return out


def run_follow(models: Models, seqs: list[Sequence], validation: list[Sequence],
               p_values: tuple[float, ...] = P_CONNECT, replicas: int = 1, seed: int = 0,
               out: Path = Path("runs/follow"), progress: bool = True, search: SearchConfig | None = None
               ) -> dict[str, Any]:
    """The experiment; results[signal][p][metric] = five numbers over sequences x replicas, and the mode that wins."""
    splits = split_report(models, seqs, validation)
    tuned = tune_on(models, validation, seed)
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(seqs) * len(p_values) * replicas, desc="follow", disable=not progress, leave=False)
    for seq in seqs:
        for p in p_values:
            for r in range(replicas):
                freeze_heap()  # the runs so far out of the collector's reach: the search's wall-time budget holds
                mask = reception_mask(p, seed, r, len(seq.features))
                for name, figures in follow_signals(models, seq, mask, tuned, seed + r, search).items():
                    rows.append({"sequence": seq.name, "p_connect": p, "replica": r, "signal": name, **figures})
                bar.update(1)
    bar.close()
    results = {name: {f"{p:g}": {m: five_numbers([r[m] for r in rows if r["signal"] == name and r["p_connect"] == p])
                                 for m in METRICS if m in rows[0]} for p in p_values}
               for name in SIGNALS if any(r["signal"] == name for r in rows)}
    return write_outputs(out, "follow", {"results": results, "p_connect": list(p_values), "replicas": replicas,
                                         "sequences": [s.name for s in seqs], "splits": splits,
                                         "tuned": tuned.as_dict(), **verdict(results)}, rows)


def verdict(results: dict[str, Any]) -> dict[str, Any]:
    """Per P, the mode whose executed motion is nearer the operator's (median raw MSE) and the smoother one; the mode
    that wins (the more accurate at most P); and the checks, each able to fail."""
    modes = [m for m in MODES if m in results]
    ps = list(results[modes[0]])

    def med(sig: str, p: str, metric: str) -> float:
        return float(results[sig][p][metric]["median"])

    per_p = {p: {"more_accurate": min(modes, key=lambda m: med(m, p, "executed_mse")),
                 "smoother": min(modes, key=lambda m: med(m, p, "executed_jerk"))} for p in ps}
    wins = {m: sum(v["more_accurate"] == m for v in per_p.values()) for m in modes}
    checks = {f"{sig}_zero_executed_collisions_and_contacts": all(
        results[sig][p][k]["max"] == 0 for p in ps for k in SAFETY) for sig in results}
    if "anchored" in results:
        checks["anchored_more_accurate_than_style_at_every_p"] = all(
            med("anchored", p, "executed_mse") <= med("style", p, "executed_mse") for p in ps)
        checks["anchored_no_jerkier_than_style_at_every_p"] = all(
            med("anchored", p, "executed_jerk") <= med("style", p, "executed_jerk") for p in ps)
        checks["anchored_more_accurate_than_kalman_clamp_at_every_p"] = all(
            med("anchored", p, "executed_mse") <= med("kalman_clamp", p, "executed_mse") for p in ps)
    return {"per_p": per_p, "winner": max(modes, key=lambda m: wins[m]), "checks": checks}
