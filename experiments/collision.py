"""Finding a collision-free expressive gesture (§4.4, Fig. 16-17): PLBM unconstrained, PLBM + EA search within the
boundary, and imitation with the reactive clamp; jerk, accuracy, collision points, MuJoCo contacts, search time."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from experiments.paper import Sequence, brain_signal, five_numbers, score, write_outputs
from robot_server.brain import BrainConfig
from robot_server.retarget import Retargeter
from robot_server.safety import JointSafety
from robot_server.sim import SimRobot
from shared.boundary import DEFAULT_BOUNDARY, UNBOUNDED, Box
from shared.features import DEFAULT_GEOMETRY, arm_points
from shared.metrics import collision_points
from shared.models.bundle import Models
from shared.policies import ReactiveClamp
from shared.search import SearchConfig

SIGNALS = ("plbm", "plbm_ea", "reactive")
METRICS = ("jerk", "mse_dtw", "collision_points", "contacts_table", "contacts_audience", "contacts_self")


def contacts(poses: np.ndarray) -> dict[str, int]:
    """Drive the MuJoCo robot with commanded limb vectors (T, 18) and count its arms' contacts."""
    robot = SimRobot()
    retarget = Retargeter(robot.limits())
    safety = JointSafety(robot.limits(), retarget(poses[0]))
    robot.data.qpos[robot.qpos_adr] = safety.last
    for pose in poses:
        robot.step_tick(safety(retarget(pose)))
    return robot.contacts.as_dict()


def collision_signals(models: Models, seq: Sequence, boundary: Box, search: SearchConfig, seed: int
                      ) -> tuple[dict[str, np.ndarray], list[float]]:
    """The three signals of §4.4 for one sequence, and the search time of every replan [ms]."""
    every = np.ones(len(seq.features), dtype=bool)
    free = BrainConfig(learn=False, search=False, hold_s=1e9, rest_s=1e9, seed=seed)
    plbm, _ = brain_signal(models, seq, every, free, boundary=UNBOUNDED)
    ea, brain = brain_signal(models, seq, every, replace(free, search=True), boundary=boundary, search_cfg=search)
    clamp = ReactiveClamp(boundary, brain.rest)
    clamp.last_inside = clamp.clamp_start(seq.features[0])
    reactive = np.stack([clamp(p)[0] for p in seq.features])
    return {"plbm": plbm, "plbm_ea": ea, "reactive": reactive}, list(brain.search_ms)


def run_collision(models: Models, seqs: list[Sequence], replicas: int = 5, seed: int = 0,
                  boundary: Box = DEFAULT_BOUNDARY, search: SearchConfig | None = None,
                  out: Path = Path("runs/collision"), progress: bool = True, mujoco: bool = True) -> dict[str, Any]:
    """The experiment; results[signal][metric] = five numbers over sequences x replicas."""
    search = search or SearchConfig()
    rows: list[dict[str, Any]] = []
    search_ms: list[float] = []
    example = None
    bar = tqdm(total=len(seqs) * replicas, desc="collision", disable=not progress, leave=False)
    for seq in seqs:
        for r in range(replicas):
            signals, times = collision_signals(models, seq, boundary, search, seed + r)
            search_ms += times
            if example is None:
                example = signals | {"A": seq.features}
            for name, sig in signals.items():
                row = {"sequence": seq.name, "replica": r, "signal": name, **score(sig, seq.features, models),
                       "collision_points": collision_points(sig, boundary)}
                if mujoco and (r == 0 or name == "plbm_ea"):  # plbm and reactive do not depend on the replica
                    row.update({f"contacts_{k}": v for k, v in contacts(sig).items()})
                rows.append(row)
            bar.update(1)
    bar.close()
    metrics = [m for m in METRICS if m in rows[0]] + ["ldlj", "sparc"]
    results = {name: {m: five_numbers([r[m] for r in rows if r["signal"] == name and m in r]) for m in metrics}
               for name in SIGNALS}
    t = np.asarray(search_ms or [0.0])
    timing = {"replans": len(search_ms), "search_ms_p50": round(float(np.percentile(t, 50)), 3),
              "search_ms_p99": round(float(np.percentile(t, 99)), 3), "search_ms_max": round(float(t.max()), 3)}
    assert example is not None
    out.mkdir(parents=True, exist_ok=True)
    files = {"fig16": str(fig16(example, boundary, out / "fig16_wrists.png")),
             "fig17": str(fig17(rows, out / "fig17_collision.png"))}
    return write_outputs(out, "collision", {"results": results, "search": timing, "boundary": boundary.to_dict(),
                                            "replicas": replicas, "sequences": [s.name for s in seqs],
                                            "files": files, "checks": checks(results)}, rows)


def checks(results: dict[str, Any]) -> dict[str, bool]:
    """The paper's claims: no collision points with the search, and smoother than the reactive clamp."""
    return {
        "plbm_ea_zero_collision_points": results["plbm_ea"]["collision_points"]["max"] == 0,
        "plbm_ea_smoother_than_reactive": results["plbm_ea"]["jerk"]["median"] < results["reactive"]["jerk"]["median"],
        "plbm_unconstrained_collides": results["plbm"]["collision_points"]["max"] > 0,
    }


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
    for ax, metric, title in zip(axes, ("jerk", "mse_dtw", "collision_points"),
                                 ("(a) jerk index", "(b) DTW-MSE vs truth", "(c) collision points"), strict=True):
        groups = [[r[metric] for r in rows if r["signal"] == s] for s in SIGNALS]
        ax.boxplot(groups, whis=(0, 100), widths=0.6)
        ax.set_xticks(range(1, len(SIGNALS) + 1), ["PLBM", "PLBM+EA", "reactive"])
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
