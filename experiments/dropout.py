"""Reconstruction in an unstable connection (§4.3, Fig. 14-15): signals A-E and the pose-streaming baselines against
P(connect), seeded Bernoulli masks, every test sequence x 5 replicas; the baselines tuned on validation clips; the
accuracy-smoothness frontier at P = 0.5."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from experiments.paper import (
    NO_LOSS,
    SIGNALS,
    Sequence,
    dropout_signals,
    five_numbers,
    run_pipeline,
    score,
    split_report,
    write_outputs,
)
from experiments.tuning import ONE_EURO_GRID, Tuned, tune
from shared.boundary import UNBOUNDED
from shared.loss import Bernoulli
from shared.models.bundle import Models

METRICS = ("mse", "mse_dtw", "lag_frames", "jerk", "ldlj", "sparc", "mse_clean")
P_CONNECT = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
FRONTIER_P = 0.5


def reception_mask(p_connect: float, seed: int, replica: int, frames: int) -> np.ndarray:
    """Which frames arrive: the same Bernoulli decisions netem and the server's shim make for (seed, run, seq)."""
    model = Bernoulli(1.0 - p_connect, seed)
    mask = np.array([not model.dropped(replica, seq) for seq in range(frames)])
    mask[0] = True
    return mask


def tune_on(models: Models, validation: list[Sequence], seed: int) -> Tuned:
    """The baselines' parameters from the validation sequences."""
    return tune(models, [(s.name, s.features, s.clean) for s in validation], seed)


def run_dropout(models: Models, seqs: list[Sequence], validation: list[Sequence],
                p_values: tuple[float, ...] = P_CONNECT, replicas: int = 5, seed: int = 0,
                out: Path = Path("runs/dropout"), progress: bool = True) -> dict[str, Any]:
    """The experiment; returns {"results": results[signal][p][metric] = five numbers, ...} and writes the files."""
    splits = split_report(models, seqs, validation)
    tuned = tune_on(models, validation, seed)
    rows: list[dict[str, Any]] = []
    sweep_rows: list[dict[str, Any]] = []
    example: dict[str, np.ndarray] | None = None
    frontier_p = min(p_values, key=lambda p: abs(p - FRONTIER_P))
    bar = tqdm(total=len(seqs) * len(p_values) * replicas, desc="dropout", disable=not progress, leave=False)
    for seq in seqs:
        b = run_pipeline(models, seq, np.ones(len(seq.features), dtype=bool), NO_LOSS, boundary=UNBOUNDED).poses
        for p in p_values:
            for r in range(replicas):
                mask = reception_mask(p, seed, r, len(seq.features))
                signals = dropout_signals(models, seq, mask, tuned, b)
                if example is None and p == frontier_p:
                    example = {**signals, "mask": mask}
                for name, sig in signals.items():
                    rows.append({"sequence": seq.name, "p_connect": p, "replica": r, "signal": name,
                                 **score(sig, seq.features, models, seq.clean)})
                if p == frontier_p:
                    for fc in ONE_EURO_GRID["min_cutoff_hz"]:
                        sig = tuned.one_euro_policy(seq.features[0], min_cutoff_hz=fc).run(seq.features, mask)
                        sweep_rows.append({"min_cutoff_hz": fc, **score(sig, seq.features, models, seq.clean)})
                bar.update(1)
    bar.close()
    results: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for name in SIGNALS:
        mine = [r for r in rows if r["signal"] == name]
        if mine:
            results[name] = {f"{p:g}": {m: five_numbers([r[m] for r in mine if r["p_connect"] == p])
                                        for m in METRICS if m in mine[0]} for p in p_values}
    frontier = frontier_points(results, sweep_rows, f"{frontier_p:g}")
    targets = anchored_targets(results, frontier) if "anchored" in results else None
    out.mkdir(parents=True, exist_ok=True)
    files = {"fig15": str(fig15(results, p_values, out / "fig15_dropout.png")),
             "frontier": str(frontier_figure(frontier, out / "frontier.png"))}
    if example is not None:
        files["fig14"] = str(fig14(example, out / "fig14_segment.png"))
    return write_outputs(out, "dropout", {"results": results, "p_connect": list(p_values), "replicas": replicas,
                                          "sequences": [s.name for s in seqs], "splits": splits,
                                          "tuned": tuned.as_dict(), "frontier": frontier, "files": files,
                                          "checks": checks(results, targets),
                                          **({"anchored_targets": targets} if targets is not None else {})}, rows)


def frontier_points(results: dict[str, Any], sweep_rows: list[dict[str, Any]], p: str) -> dict[str, Any]:
    """Median raw MSE and jerk of every signal at one P, and of E_1euro across its cut-offs (the tuned beta)."""
    points = {name: {"mse": per[p]["mse"]["median"], "jerk": per[p]["jerk"]["median"]}
              for name, per in results.items()}
    curve = []
    for fc in sorted({r["min_cutoff_hz"] for r in sweep_rows}):
        mine = [r for r in sweep_rows if r["min_cutoff_hz"] == fc]
        curve.append({"min_cutoff_hz": fc, "mse": round(float(np.median([r["mse"] for r in mine])), 6),
                      "jerk": round(float(np.median([r["jerk"] for r in mine])), 6)})
    dominated = {a: [b for b in points if b != a and points[b]["mse"] <= points[a]["mse"]
                     and points[b]["jerk"] <= points[a]["jerk"]] for a in points if a != "A"}
    return {"p_connect": float(p), "points": points, "E_1euro_sweep": curve,
            "dominated_by": {a: [b for b in bs if b != "A"] for a, bs in dominated.items()}}


def _median(results: dict[str, Any], sig: str, p: str, metric: str) -> float:
    """A signal's median of a metric at P(connect) p."""
    return float(results[sig][p][metric]["median"])


def checks(results: dict[str, Any], targets: dict[str, dict[str, Any]] | None = None) -> dict[str, bool]:
    """The paper's orderings on medians (DTW-MSE, as the paper scores), and the raw-accuracy facts beside them; with
    `anchored_targets`, whether each holds at every P."""
    def med(sig: str, p: str, m: str) -> float:
        return _median(results, sig, p, m)

    ps = list(results["D"])
    high = [p for p in ps if float(p) >= 0.5]
    out = {
        "D_smoother_than_E_every_p": all(med("D", p, "jerk") < med("E", p, "jerk") for p in ps),
        "D_within_15pct_of_B_dtw_for_p_ge_0.5": all(med("D", p, "mse_dtw") <= 1.15 * med("B", p, "mse_dtw")
                                                    for p in high),
        "D_more_accurate_than_E_raw_every_p": all(med("D", p, "mse") < med("E", p, "mse") for p in ps),
        "D_more_accurate_than_kalman_raw_every_p": all(med("D", p, "mse") < med("kalman", p, "mse") for p in ps),
    }
    if "C" in results:
        out["D_at_least_as_accurate_as_C_dtw_most_p"] = (
            sum(med("D", p, "mse_dtw") <= med("C", p, "mse_dtw") for p in ps) > len(ps) / 2)
    if targets is not None:
        names = dict.fromkeys(k for per in targets.values() for k, v in per.items() if isinstance(v, bool))
        out |= {f"anchored_{k}": all(per[k] for per in targets.values() if k in per) for k in names}
    return out


POSE_BASELINES = ("E", "extrapolate", "kalman")  # the accuracy target's: the best of these at each P


def anchored_targets(results: dict[str, Any], frontier: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """The anchored mode's targets at each P (medians): its raw MSE against the best pose baseline's, its jerk against
    max(0.5 x the Kalman filter's, 1.5 x the truth's) and against half E's, the signals both more accurate and
    smoother (with the One-Euro sweep's cut-offs at the frontier's P), its lag, and with a noise-free motion known
    its MSE against that motion next to every other signal's. Which target applies to which data (clean mocap, a
    noisy tracker, synthetic) is the reader's: every one is reported."""
    def med(sig: str, p: str, m: str) -> float:
        return _median(results, sig, p, m)

    out: dict[str, dict[str, Any]] = {}
    for p in results["anchored"]:
        mse, jerk = med("anchored", p, "mse"), med("anchored", p, "jerk")
        best = min(med(b, p, "mse") for b in POSE_BASELINES)
        jerk_target = max(0.5 * med("kalman", p, "jerk"), 1.5 * med("A", p, "jerk"))
        rivals = [s for s in results if s not in ("A", "B", "anchored")]
        dominated = [s for s in rivals if med(s, p, "mse") <= mse and med(s, p, "jerk") <= jerk]
        if frontier is not None and f"{frontier['p_connect']:g}" == p:
            dominated += [f"E_1euro@{c['min_cutoff_hz']:g}Hz" for c in frontier["E_1euro_sweep"]
                          if c["mse"] <= mse and c["jerk"] <= jerk]
        row: dict[str, Any] = {
            "mse_over_best_pose_baseline": round(mse / best, 3), "jerk_over_target": round(jerk / jerk_target, 3),
            "jerk_over_E": round(jerk / med("E", p, "jerk"), 3), "dominated_by": dominated,
            "lag_frames": med("anchored", p, "lag_frames"),
            "mse_at_most_best_pose_baseline": mse <= best, "jerk_within_target": jerk <= jerk_target,
            "not_dominated": not dominated, "jerk_at_most_half_E": jerk <= 0.5 * med("E", p, "jerk"),
        }
        if float(p) >= 0.5:
            row["lag_at_most_1_for_p_ge_0.5"] = row["lag_frames"] <= 1
        if "mse_clean" in results["anchored"][p]:
            clean = med("anchored", p, "mse_clean")
            nearest = min(med(s, p, "mse_clean") for s in rivals if "mse_clean" in results[s][p])
            row["mse_clean_over_nearest_other"] = round(clean / nearest, 3)
            row["mse_clean_at_most_every_other"] = clean <= nearest
        out[p] = row
    return out


def fig15(results: dict[str, Any], p_values: tuple[float, ...], path: Path) -> Path:
    """Box plots of raw accuracy, DTW accuracy and smoothness against P(connect) for every signal."""
    names = [s for s in SIGNALS if s in results and s != "A"]
    colors = {s: signal_color(s) for s in names}
    fig, axes = plt.subplots(3, 1, figsize=(12, 9), sharex=True)
    width = 0.8 / len(names)
    for ax, metric, label in ((axes[0], "mse", "raw MSE vs A"), (axes[1], "mse_dtw", "DTW-MSE vs A"),
                              (axes[2], "jerk", "jerk index (eq. 31)")):
        for k, name in enumerate(names):
            stats = [results[name][f"{p:g}"][metric] for p in p_values]
            pos = np.arange(len(p_values)) + (k - len(names) / 2 + 0.5) * width
            for x, st in zip(pos, stats, strict=True):
                ax.plot([x, x], [max(st["min"], 1e-6), max(st["max"], 1e-6)], color=colors[name], lw=0.8)
                ax.add_patch(plt.Rectangle((x - width / 2.5, max(st["q1"], 1e-6)), width / 1.25,
                                           max(st["q3"] - st["q1"], 1e-9), color=colors[name], alpha=0.6))
                ax.plot([x - width / 2.5, x + width / 2.5], [max(st["median"], 1e-6)] * 2, color="k", lw=1)
            ax.plot([], [], color=colors[name], lw=6, alpha=0.6, label=name)
        ax.set_ylabel(label)
        ax.set_yscale("log")
    axes[0].legend(ncol=len(names), fontsize=8, loc="upper right")
    axes[2].set_xticks(np.arange(len(p_values)), [f"{p:g}" for p in p_values])
    axes[2].set_xlabel("P(connect)")
    fig.suptitle("Fig. 15: sequences x replicas; boxes q1-q3, whiskers min-max, black median", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def signal_color(name: str) -> str:
    """One colour per signal in every figure."""
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    names = [*SIGNALS, "anchored"]
    return matplotlib.colors.to_hex(palette[names.index(name) % len(palette)]) if name in names else "0.5"


def frontier_figure(frontier: dict[str, Any], path: Path, title: str = "") -> Path:
    """Raw MSE against jerk at one P: every signal a point, E_1euro across its cut-offs a curve."""
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for name, pt in frontier["points"].items():
        if name == "A":  # the truth has no error: its jerk is a line
            ax.axvline(pt["jerk"], color="0.3", ls=":", lw=1, label=f"the truth's jerk ({pt['jerk']:.3g})")
            continue
        ax.scatter(max(pt["jerk"], 1e-5), max(pt["mse"], 1e-6), s=60, zorder=3, color=signal_color(name))
        ax.annotate(name, (max(pt["jerk"], 1e-5), max(pt["mse"], 1e-6)), textcoords="offset points", xytext=(5, 4),
                    fontsize=8)
    curve = frontier["E_1euro_sweep"]
    if curve:
        ax.plot([max(c["jerk"], 1e-5) for c in curve], [max(c["mse"], 1e-6) for c in curve], "--", color="0.4",
                lw=1, label="E_1euro, min cut-off " + ", ".join(f"{c['min_cutoff_hz']:g}" for c in curve) + " Hz")
    ax.legend(fontsize=7, loc="best", framealpha=0.6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("jerk index (eq. 31), smoother to the left")
    ax.set_ylabel("raw MSE vs truth, more accurate lower")
    ax.set_title(title or f"accuracy against smoothness at P(connect) = {frontier['p_connect']:g} (medians)",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig14(example: dict[str, np.ndarray], path: Path, feature: int = 13, frames: int = 240) -> Path:
    """One segment at P = 0.5: the right forearm's vertical component for every signal, lost frames shaded."""
    mask = example["mask"]
    start = min(60, max(len(mask) - frames, 0))
    t = np.arange(start, min(start + frames, len(mask)))
    names = [s for s in SIGNALS if s in example]
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.2 * len(names)), sharex=True)
    for ax, name in zip(axes, names, strict=True):
        ax.plot(t, example["A"][t, feature], color="0.6", lw=1, label="A")
        ax.plot(t, example[name][t, feature], lw=1.2, label=name)
        for k in t[~mask[t]]:
            ax.axvspan(k - 0.5, k + 0.5, color="r", alpha=0.06, lw=0)
        ax.set_ylabel(name, rotation=0, labelpad=28)
    axes[-1].set_xlabel("frame (red: lost frames)")
    fig.suptitle("Fig. 14: one segment at P(connect) = 0.5 (right forearm, y)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
