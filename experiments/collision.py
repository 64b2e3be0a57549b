"""Finding a collision-free expressive gesture (§4.4, Fig. 16-17): PLBM unconstrained, PLBM + EA search within the
boundary, and imitation with the reactive clamp; jerk, accuracy, and collisions counted where they can fail: on the
command before the clamp, and on the motion the MuJoCo robot executed (contacts by kind); search time."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from experiments.paper import Sequence, five_numbers, run_pipeline, score, write_outputs
from robot_server.body import BodyModel
from robot_server.brain import rest_pose
from robot_server.pipeline import JointCommand, PipelineConfig
from robot_server.retarget import JointLimits
from robot_server.safety import JointGuard, SafetyConfig
from robot_server.sim import Execution
from shared.boundary import DEFAULT_BOUNDARY, UNBOUNDED, Box
from shared.features import DEFAULT_GEOMETRY, arm_points
from shared.metrics import collision_points, jerk_index, mse
from shared.models.bundle import Models
from shared.policies import ReactiveClamp
from shared.process import freeze_heap
from shared.search import SearchConfig

# plbm: unconstrained; plbm_ea: the search against the robot's body and the boundary on the executed motion, with the
# last line; plbm_ea_points: the paper's search (decoded points in the box) without the last line; reactive: the
# paper's clamp on the operator's poses, with the last line
SIGNALS = ("plbm", "plbm_ea", "plbm_ea_points", "reactive", "anchored_ea")
METRICS = ("jerk", "mse", "mse_dtw", "lag_frames", "crossings_pre_clamp", "crossing_ticks", "clamp_ticks",
           "guard_ticks", "executed_mse", "executed_jerk", "executed_collision_points", "contacts_table",
           "contacts_audience", "contacts_self", "ldlj", "sparc")


@dataclass
class Commanded:
    """One signal's command stream, before and after the reactive clamp."""

    poses: np.ndarray  # (T, 18) after the clamp: what goes to retargeting
    pre_clamp: np.ndarray  # (T, 18)
    clamped: np.ndarray  # (T,) bool
    q: np.ndarray  # (T, 12) joint targets after retargeting, the joint limits, the velocity limit (and the last line)
    start: int = 0  # the first tick the signal decides (before it: the boundary condition, not counted)
    guard_ticks: int = 0  # ticks on which the last line cut the joint step
    execution: Execution | None = None  # the robot run beside the command, when the last line checked from it


def execute(q: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
    """Drive the MuJoCo robot with joint targets (T, 12), as the live robot does; returns the executed limb vectors
    (T, 18) and the arms' contacts by kind."""
    run = Execution(q[0])
    for target in q:
        run.step(target)
    return run.executed, run.robot.contacts.as_dict()


def reactive_clamp(poses: np.ndarray, boundary: Box = DEFAULT_BOUNDARY) -> tuple[np.ndarray, np.ndarray]:
    """The paper's reactive clamp over a pose stream (T, 18), from a start inside: the clamped poses and which ticks
    it changed (T,)."""
    clamp = ReactiveClamp(boundary, rest_pose())
    clamp.last_inside = clamp.clamp_start(poses[0])
    out = [clamp(f) for f in poses]
    return np.stack([o[0] for o in out]), np.array([o[1] for o in out])


def joint_targets(poses: np.ndarray, cfg: PipelineConfig | None = None, boundary: Box = DEFAULT_BOUNDARY
                  ) -> tuple[np.ndarray, int, Execution | None]:
    """The joint targets (T, 12) of a command stream (T, 18) that no pipeline made (the reactive baseline), through
    the live robot's joint command, the guarded ticks, and with the last line on (unless `cfg.safety.guard` is off)
    the robot run beside it, whose measured joints the last line checks from."""
    cfg = cfg or PipelineConfig()
    guard = (JointGuard(BodyModel.of_robot(cfg.robot), boundary, cfg.safety, JointLimits.default(),
                        cfg.max_joint_speed_rad_s / cfg.tick_hz) if cfg.safety.guard else None)
    joints = JointCommand(JointLimits.default(), cfg.tick_hz, cfg.max_joint_speed_rad_s, initial_pose=poses[0],
                          guard=guard)
    if guard is None:
        return np.stack([joints(p) for p in poses]), 0, None
    run = Execution(joints.safety.last, cfg.robot, cfg.tick_hz)
    q = []
    for p in poses:
        q.append(joints(p, measured=run.measured))
        run.step(q[-1])
    return np.stack(q), guard.cut, run


def safety_figures(c: Commanded, boundary: Box, mujoco: bool = True, truth: np.ndarray | None = None,
                   models: Models | None = None) -> dict[str, float]:
    """Crossings of the command before the clamp, clamp ticks, last-line ticks, and collisions of the executed motion
    (eq. 32), from the signal's first decided tick; with the truth, the executed motion's raw MSE and jerk (what the
    operator sees the robot do: the joint limits, the velocity limit, the last line and the servo's lag included)."""
    per_tick = [collision_points(p[None], boundary) for p in c.pre_clamp[c.start :]]
    out: dict[str, float] = {"crossings_pre_clamp": float(sum(per_tick)),
                             "crossing_ticks": float(np.count_nonzero(per_tick)),
                             "clamp_ticks": float(np.count_nonzero(c.clamped[c.start :])),
                             "guard_ticks": float(c.guard_ticks)}
    if mujoco:
        executed, kinds = ((c.execution.executed, c.execution.robot.contacts.as_dict()) if c.execution is not None
                           else execute(c.q))
        out["executed_collision_points"] = float(collision_points(executed[c.start :], boundary))
        if truth is not None and models is not None:
            std = models.decoder.pose_std
            ex = std.apply(executed[c.start :])
            out["executed_mse"] = mse(ex, std.apply(truth[c.start :]))
            out["executed_jerk"] = jerk_index(ex)
        out.update({f"contacts_{k}": float(v) for k, v in kinds.items()})
    return out


def collision_signals(models: Models, seq: Sequence, boundary: Box, search: SearchConfig, seed: int
                      ) -> tuple[dict[str, Commanded], list[float]]:
    """The signals of §4.4 for one sequence, and the search time of every replan of `plbm_ea` [ms]."""
    every = np.ones(len(seq.features), dtype=bool)
    p = models.decoder.config.context_frames
    live = SafetyConfig()  # the live robot's: the body-aware search and the last line

    def searched(mode: str, safety: SafetyConfig, paper: bool = False) -> tuple[Commanded, list[float]]:
        cfg = PipelineConfig.offline(search=True, seed=seed, search_cfg=search, mode=mode, safety=safety,  # type: ignore[arg-type]
                                     search_after_command=not paper, follow_correction=not paper, relax=not paper)
        run = run_pipeline(models, seq, every, cfg, boundary=boundary)
        guard = run.pipeline.guard
        return (Commanded(run.poses, run.pre_clamp, run.clamped, run.q, p, 0 if guard is None else guard.cut,
                          run.execution), list(run.brain.search_ms))

    plbm = run_pipeline(models, seq, every, PipelineConfig.offline(seed=seed), boundary=UNBOUNDED)  # no search/clamp
    ea, times = searched("style", live)
    points, _ = searched("style", SafetyConfig(model="box", guard=False), paper=True)  # the paper's search
    reactive_poses, reactive_clamped = reactive_clamp(seq.features, boundary)
    q_reactive, guarded, executed = joint_targets(reactive_poses, PipelineConfig(safety=live), boundary)
    out = {"plbm": Commanded(plbm.poses, plbm.poses, np.zeros(len(every), dtype=bool), plbm.q, p),
           "plbm_ea": ea, "plbm_ea_points": points,
           "reactive": Commanded(reactive_poses, seq.features, reactive_clamped, q_reactive, p,
                                 guarded, executed)}
    if models.anchored is not None:
        out["anchored_ea"], more = searched("anchored", live)
        times += more
    return out, times


def run_collision(models: Models, seqs: list[Sequence], replicas: int = 5, seed: int = 0,
                  boundary: Box = DEFAULT_BOUNDARY, search: SearchConfig | None = None,
                  out: Path = Path("runs/collision"), progress: bool = True, mujoco: bool = True) -> dict[str, Any]:
    """The experiment; results[signal][metric] = five numbers over sequences x replicas."""
    search = search or SearchConfig()
    rows: list[dict[str, Any]] = []
    search_ms: list[float] = []
    ticks = 0
    example = None
    bar = tqdm(total=len(seqs) * replicas, desc="collision", disable=not progress, leave=False)
    for seq in seqs:
        fixed: dict[str, dict[str, float]] = {}  # only the searching signals (*_ea) depend on the replica's seed
        for r in range(replicas):
            # what the runs so far left (rows, MuJoCo scenes) out of the collector's reach, as the live robot's heap
            # is at start: a full collection walked it for 25 ms here, a pause the timed replans met
            freeze_heap()
            signals, times = collision_signals(models, seq, boundary, search, seed + r)
            search_ms += times
            ticks += len(seq.features) - models.decoder.config.context_frames
            if example is None:
                example = {k: v.poses for k, v in signals.items()} | {"A": seq.features}
            for name, sig in signals.items():
                if name not in fixed or name.endswith("_ea"):
                    fixed[name] = {**score(sig.poses, seq.features, models, seq.clean),
                                   **safety_figures(sig, boundary, mujoco, seq.features, models)}
                rows.append({"sequence": seq.name, "replica": r, "signal": name, **fixed[name]})
            bar.update(1)
    bar.close()
    metrics = [m for m in METRICS if m in rows[0]]
    results = {name: {m: five_numbers([r[m] for r in rows if r["signal"] == name]) for m in metrics}
               for name in SIGNALS if any(r["signal"] == name for r in rows)}
    t = np.asarray(search_ms or [0.0])
    ea_rows = [r for r in rows if r["signal"] == "plbm_ea"]
    timing = {"replans": len(search_ms), "search_ms_p50": round(float(np.percentile(t, 50)), 3),
              "search_ms_p99": round(float(np.percentile(t, 99)), 3), "search_ms_max": round(float(t.max()), 3),
              "over_budget": int(np.sum(t > (search.budget_ms or np.inf))), "budget_ms": search.budget_ms,
              "limit_ms": search.limit_ms,
              "plbm_ea_ticks": ticks,
              "plbm_ea_crossing_tick_frac": round(sum(r["crossing_ticks"] for r in ea_rows) / max(ticks, 1), 6)}
    assert example is not None
    out.mkdir(parents=True, exist_ok=True)
    files = {"fig16": str(fig16(example, boundary, out / "fig16_wrists.png")),
             "fig17": str(fig17(rows, out / "fig17_collision.png"))}
    return write_outputs(out, "collision", {"results": results, "search": timing, "boundary": boundary.to_dict(),
                                            "replicas": replicas, "sequences": [s.name for s in seqs],
                                            "files": files, "checks": checks(results, timing)}, rows)


def checks(results: dict[str, Any], timing: dict[str, Any] | None = None) -> dict[str, bool]:
    """The claims, counted where they can fail: on the command before the clamp and on the executed motion."""
    ea, free, clamp = results["plbm_ea"], results["plbm"], results["reactive"]
    out = {
        "plbm_ea_zero_crossings_pre_clamp": ea["crossings_pre_clamp"]["max"] == 0,
        "plbm_ea_jerk_at_most_reactive": ea["jerk"]["median"] <= clamp["jerk"]["median"],
        "plbm_ea_mse_within_1.3x_plbm": ea["mse"]["median"] <= 1.3 * free["mse"]["median"],
        "plbm_unconstrained_crosses": free["crossings_pre_clamp"]["max"] > 0,
    }
    if timing is not None:
        out["plbm_ea_crossing_free_ticks_at_least_99pct"] = timing["plbm_ea_crossing_tick_frac"] <= 0.01
        if timing.get("budget_ms"):
            out["search_p99_within_budget"] = timing["search_ms_p99"] <= timing["budget_ms"]
            out["search_max_within_limit"] = timing["search_ms_max"] <= timing["limit_ms"]
    if "executed_collision_points" in ea:
        out["plbm_ea_zero_executed_collision_points"] = ea["executed_collision_points"]["max"] == 0
        out["plbm_ea_zero_contacts"] = all(ea[f"contacts_{k}"]["max"] == 0 for k in ("table", "audience", "self"))
    return out


def fig16(signals: dict[str, np.ndarray], boundary: Box, path: Path) -> Path:
    """Wrist points in three views with the boundary: truth, PLBM unconstrained, PLBM + EA (Fig. 16)."""
    views = (("top: z vs x", 0, 2), ("side: y vs z", 2, 1), ("front: y vs x", 0, 1))
    shown = ("A", "plbm", "plbm_ea")
    fig, axes = plt.subplots(len(shown), 3, figsize=(9, 8.5))
    lo, hi = np.asarray(boundary.lower_m), np.asarray(boundary.upper_m)
    for row, name in enumerate(shown):
        wrists = arm_points(signals[name], DEFAULT_GEOMETRY)[:, :, 2, :]  # (T, arm, xyz)
        for col, (title, a, b) in enumerate(views):
            ax = axes[row, col]
            for arm, color in ((0, "tab:blue"), (1, "tab:red")):
                ax.plot(wrists[:, arm, a], wrists[:, arm, b], ".", ms=1.5, color=color, alpha=0.5)
            ax.add_patch(plt.Rectangle((lo[a], lo[b]), hi[a] - lo[a], hi[b] - lo[b], fill=False, ec="orange", lw=1.5))
            ax.set_aspect("equal")
            ax.set_xlim(-0.8, 0.8)
            ax.set_ylim(-0.8, 0.8)
            if row == 0:
                ax.set_title(title, fontsize=9)
            if col == 0:
                ax.set_ylabel({"A": "(a) truth", "plbm": "(b) PLBM", "plbm_ea": "(c) PLBM + EA"}[name])
    fig.suptitle("Fig. 16: wrist points (torso frame, m) and the boundary", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig17(rows: list[dict[str, Any]], path: Path) -> Path:
    """Box plots of jerk, accuracy and collision points per signal (Fig. 17)."""
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
    for ax, metric, title in zip(axes, ("jerk", "mse", "crossings_pre_clamp"),
                                 ("(a) jerk index", "(b) raw MSE vs truth", "(c) crossings before the clamp"),
                                 strict=True):
        shown = [s for s in SIGNALS if any(r["signal"] == s for r in rows)]
        groups = [[r[metric] for r in rows if r["signal"] == s] for s in shown]
        ax.boxplot(groups, whis=(0, 100), widths=0.6)
        ax.set_xticks(range(1, len(shown) + 1), shown, fontsize=7)
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
