"""Reconstruction in an unstable connection (§4.3, Fig. 14-15): signals A-E and two pose baselines against
P(connect), seeded Bernoulli masks, 15 sequences x 5 replicas."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from experiments.paper import SIGNALS, Sequence, dropout_signals, five_numbers, learned_associator, score, write_outputs
from shared.loss import Bernoulli
from shared.models.bundle import Models

METRICS = ("mse_dtw", "jerk", "ldlj", "sparc")
P_CONNECT = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def reception_mask(p_connect: float, seed: int, replica: int, frames: int) -> np.ndarray:
    """Which frames arrive: the same Bernoulli decisions netem and the server's shim make for (seed, run, seq)."""
    model = Bernoulli(1.0 - p_connect, seed)
    mask = np.array([not model.dropped(replica, seq) for seq in range(frames)])
    mask[0] = True
    return mask


def run_dropout(models: Models, seqs: list[Sequence], p_values: tuple[float, ...] = P_CONNECT, replicas: int = 5,
                seed: int = 0, out: Path = Path("runs/dropout"), progress: bool = True) -> dict[str, Any]:
    """The experiment; returns {"results": results[signal][p][metric] = five numbers, ...} and writes the files."""
    rows: list[dict[str, Any]] = []
    assoc = {s.name: learned_associator(models, s) for s in seqs if s.z_f is not None}
    example: dict[str, np.ndarray] | None = None
    total = len(seqs) * len(p_values) * replicas
    bar = tqdm(total=total, desc="dropout", disable=not progress, leave=False)
    for seq in seqs:
        for p in p_values:
            for r in range(replicas):
                mask = reception_mask(p, seed, r, len(seq.features))
                signals = dropout_signals(models, seq, mask, assoc.get(seq.name))
                if example is None and abs(p - 0.5) < 1e-9:
                    example = {**signals, "mask": mask}
                for name, sig in signals.items():
                    rows.append({"sequence": seq.name, "p_connect": p, "replica": r, "signal": name,
                                 **score(sig, seq.features, models)})
                bar.update(1)
    bar.close()
    results: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for name in SIGNALS:
        mine = [r for r in rows if r["signal"] == name]
        if not mine:
            continue
        results[name] = {f"{p:g}": {m: five_numbers([r[m] for r in mine if r["p_connect"] == p]) for m in METRICS}
                         for p in p_values}
    out.mkdir(parents=True, exist_ok=True)
    files = {"fig15": str(fig15(results, p_values, out / "fig15_dropout.png"))}
    if example is not None:
        files["fig14"] = str(fig14(example, models, out / "fig14_segment.png"))
    return write_outputs(out, "dropout", {"results": results, "p_connect": list(p_values), "replicas": replicas,
                                          "sequences": [s.name for s in seqs], "files": files,
                                          "checks": checks(results)}, rows)


def checks(results: dict[str, Any]) -> dict[str, bool]:
    """The paper's orderings on medians: D smoother than E at every P; D within 15% of B's accuracy for P >= 0.5;
    D at least as accurate as C for most P."""
    def med(sig: str, p: str, m: str) -> float:
        return results[sig][p][m]["median"]

    ps = list(results["D"])
    out = {
        "D_smoother_than_E_every_p": all(med("D", p, "jerk") < med("E", p, "jerk") for p in ps),
        "D_within_15pct_of_B_for_p_ge_0.5": all(med("D", p, "mse_dtw") <= 1.15 * med("B", p, "mse_dtw")
                                                for p in ps if float(p) >= 0.5),
    }
    if "C" in results:
        out["D_at_least_as_accurate_as_C_most_p"] = (
            sum(med("D", p, "mse_dtw") <= med("C", p, "mse_dtw") for p in ps) > len(ps) / 2)
    return out


def fig15(results: dict[str, Any], p_values: tuple[float, ...], path: Path) -> Path:
    """Box plots of accuracy and smoothness against P(connect) for every signal."""
    names = [s for s in ("B", "C", "D", "E", "extrapolate", "kalman", "A") if s in results]
    colors = dict(zip(names, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    width = 0.8 / len(names)
    for ax, metric, label in ((axes[0], "mse_dtw", "DTW-MSE vs A"), (axes[1], "jerk", "jerk index (eq. 31)")):
        for k, name in enumerate(names):
            stats = [results[name][f"{p:g}"][metric] for p in p_values]
            pos = np.arange(len(p_values)) + (k - len(names) / 2 + 0.5) * width
            for x, st in zip(pos, stats, strict=True):
                ax.plot([x, x], [st["min"], st["max"]], color=colors[name], lw=0.8)
                ax.add_patch(plt.Rectangle((x - width / 2.5, st["q1"]), width / 1.25, st["q3"] - st["q1"],
                                           color=colors[name], alpha=0.6))
                ax.plot([x - width / 2.5, x + width / 2.5], [st["median"]] * 2, color="k", lw=1)
            ax.plot([], [], color=colors[name], lw=6, alpha=0.6, label=name)
        ax.set_ylabel(label)
        ax.set_yscale("log")
    axes[0].legend(ncol=len(names), fontsize=8, loc="upper right")
    axes[1].set_xticks(np.arange(len(p_values)), [f"{p:g}" for p in p_values])
    axes[1].set_xlabel("P(connect)")
    fig.suptitle("Fig. 15: 15 sequences x replicas; boxes q1-q3, whiskers min-max, black median", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig14(example: dict[str, np.ndarray], models: Models, path: Path, feature: int = 13, frames: int = 240) -> Path:
    """One segment at P = 0.5: the right forearm's vertical component for every signal, lost frames shaded."""
    mask = example["mask"]
    start = 60
    t = np.arange(start, min(start + frames, len(mask)))
    names = [s for s in SIGNALS if s in example]
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.3 * len(names)), sharex=True)
    for ax, name in zip(axes, names, strict=True):
        ax.plot(t, example["A"][t, feature], color="0.6", lw=1, label="A")
        ax.plot(t, example[name][t, feature], lw=1.2, label=name)
        for k in t[~mask[t]]:
            ax.axvspan(k - 0.5, k + 0.5, color="r", alpha=0.06, lw=0)
        ax.set_ylabel(name, rotation=0, labelpad=20)
    axes[-1].set_xlabel("frame (red: lost frames)")
    fig.suptitle("Fig. 14: one segment at P(connect) = 0.5 (right forearm, y)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

