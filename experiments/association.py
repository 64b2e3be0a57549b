"""Coping with decoupling using the associator (§4.2, Fig. 12-13): recall the gesture from the faces alone, decode
it, and compare it with the truth, with B and with simple references.

The associator learns the way the live robot does: online, from the frames before the one recalled. A second
condition learns a whole session and recalls on another session of the same subject in the same situation (new
motion and faces); the old in-sample condition (learn everything, then recall) is kept as an upper bound."""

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
    Sequence,
    five_numbers,
    learned_associator,
    new_associator,
    run_pipeline,
    score,
    write_outputs,
)
from robot_server.brain import BrainConfig
from shared.associator import Associator
from shared.boundary import UNBOUNDED
from shared.models.bundle import Models

SIGNALS = ("recalled_online", "recalled_cross", "recalled_in_sample", "recalled_online_best_node",
           "recalled_cross_best_node", "session_mean", "random_node", "B")
SHIPPED = BrainConfig().recall_sharpness  # the robot's recall; the `*_best_node` signals are the paper's (None)
SHIPPED_MIN_HITS = BrainConfig().recall_min_hits  # ... and the hits a node needs to take part (the paper's: tau)
METRICS = ("mse", "mse_dtw", "lag_frames", "mse_dtw_vs_B", "jerk", "ldlj", "sparc")


def recalled_styles(a: Associator, seq: Sequence, learn_online: bool = False,
                    sharpness: float | None = SHIPPED, min_hits: int | None = SHIPPED_MIN_HITS) -> np.ndarray:
    """The gesture style recalled at every frame from the operator's and the audience's faces (eq. 22-24), blended
    over the nodes with `sharpness` and `min_hits` as the robot recalls (None, None: the best node alone of those
    seen tau times, the paper's).

    `learn_online`: recall frame t, then learn it, so each recall knows only the frames before it; before any node
    can recall, the running mean of the styles learned so far stands in (the brain would hold its last style).
    """
    assert seq.z_f is not None and seq.z_a is not None
    out = []
    total, count = np.zeros(seq.z_g.shape[1]), 0
    for t in range(len(seq.z_g)):
        r = a.recall({"face_operator": seq.z_f[t], "face_audience": seq.z_a[t]}, "gesture", sharpness=sharpness,
                     min_hits=min_hits)
        if r is not None:
            out.append(r.vector)
        else:
            out.append(total / count if count else seq.z_g[0])
        if learn_online:
            a.learn([seq.z_f[t], seq.z_a[t], seq.z_g[t]])
            total, count = total + seq.z_g[t], count + 1
    return np.asarray(out)


def running_mean(z: np.ndarray) -> np.ndarray:
    """The mean style of the session so far, at every frame (causal)."""
    return np.cumsum(z, axis=0) / np.arange(1, len(z) + 1)[:, None]


def decode_styles(models: Models, seq: Sequence, styles: np.ndarray) -> np.ndarray:
    """The brain decoding a given style per frame (all frames 'fresh' with that style), unbounded."""
    forced = Sequence(seq.name, seq.features, styles, None, None)
    return run_pipeline(models, forced, np.ones(len(styles), dtype=bool), NO_LOSS, boundary=UNBOUNDED).poses


def run_association(models: Models, seqs: list[Sequence], other_sessions: list[Sequence], replicas: int = 5,
                    seed: int = 0, out: Path = Path("runs/associator"), progress: bool = True) -> dict[str, Any]:
    """The experiment; `other_sessions[k]` is another session of `seqs[k]`'s subject and situation; replicas draw
    different random nodes for the baseline."""
    pairs = [(s, o) for s, o in zip(seqs, other_sessions, strict=True) if s.z_f is not None and o.z_f is not None]
    rows: list[dict[str, Any]] = []
    nodes = []
    example = None
    for seq, other in tqdm(pairs, desc="associator", disable=not progress, leave=False):
        a = learned_associator(seq)
        st = a.stats()
        nodes.append(st)
        z_in = recalled_styles(a, seq)
        z_online = recalled_styles(new_associator(seq), seq, learn_online=True)
        learned_other = learned_associator(other)
        z_cross = recalled_styles(learned_other, seq)
        b = decode_styles(models, seq, seq.z_g)
        fixed = {"recalled_online": decode_styles(models, seq, z_online),
                 "recalled_cross": decode_styles(models, seq, z_cross),
                 "recalled_online_best_node": decode_styles(models, seq, recalled_styles(
                     new_associator(seq), seq, learn_online=True, sharpness=None, min_hits=None)),
                 "recalled_cross_best_node": decode_styles(models, seq, recalled_styles(
                     learned_other, seq, sharpness=None, min_hits=None)),
                 "recalled_in_sample": decode_styles(models, seq, z_in),
                 "session_mean": decode_styles(models, seq, running_mean(seq.z_g)), "B": b}
        kept = np.nonzero(a.hits >= a.cfg.prune_hits)[0]
        for r in range(replicas):
            rng = np.random.default_rng(seed + r)
            z_rand = np.repeat(a.weights("gesture")[rng.choice(kept)][None], len(seq.z_g), axis=0)
            signals = {**fixed, "random_node": decode_styles(models, seq, z_rand)}
            for name, sig in signals.items():
                vs_b = score(sig, b, models)
                rows.append({"sequence": seq.name, "replica": r, "signal": name,
                             **score(sig, seq.features, models, seq.clean), "mse_dtw_vs_B": vs_b["mse_dtw"],
                             **{k: v for k, v in st.items()}})
        if example is None:
            example = (seq, a, fixed["recalled_online"], z_online)
    results = {name: {m: five_numbers([r[m] for r in rows if r["signal"] == name]) for m in METRICS}
               for name in SIGNALS}
    before = sum(n["nodes"] for n in nodes)
    after = sum(n["nodes_after_pruning"] for n in nodes)
    pruning = {"nodes_before": before, "nodes_after": after, "fewer_pct": round(100 * (1 - after / max(before, 1)), 1),
               "per_sequence": nodes}
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    if example is not None:
        files["fig12"] = str(fig12(*example[:2], out / "fig12_associator.png"))
        files["fig13"] = str(fig13(example[0], example[2], out / "fig13_recalled.png"))
    med = {s: results[s]["mse"]["median"] for s in SIGNALS}
    return write_outputs(out, "associator", {
        "results": results, "pruning": pruning, "replicas": replicas, "sequences": [s.name for s, _ in pairs],
        "other_sessions": [o.name for _, o in pairs], "files": files, "recall_sharpness": SHIPPED,
        "recall_min_hits": SHIPPED_MIN_HITS,
        "checks": {"recalled_online_beats_random_node": med["recalled_online"] < med["random_node"],
                   "recalled_online_beats_session_mean": med["recalled_online"] < med["session_mean"],
                   "recalled_cross_beats_session_mean": med["recalled_cross"] < med["session_mean"],
                   "blended_recall_beats_the_best_node_online": med["recalled_online"]
                   < med["recalled_online_best_node"],
                   "blended_recall_beats_the_best_node_across_sessions": med["recalled_cross"]
                   < med["recalled_cross_best_node"],
                   "pruning_removes_nodes": after < before}}, rows)


def _pca2(x: np.ndarray, basis: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    mean = x.mean(0) if basis is None else basis[0]
    if basis is None:
        _, _, vt = np.linalg.svd(x - mean, full_matrices=False)
        basis = np.vstack([mean, vt[:2]])
    return (x - basis[0]) @ basis[1:].T, basis


def fig12(seq: Sequence, a: Associator, path: Path) -> Path:
    """The gesture styles of the data (grey trail) and the associator's nodes before and after pruning (Fig. 12)."""
    data, basis = _pca2(seq.z_g)
    w, _ = _pca2(a.weights("gesture"), basis)
    kept = a.hits >= a.cfg.prune_hits
    fig, axes = plt.subplots(1, 2, figsize=(9, 4), sharex=True, sharey=True)
    for ax, mask, title in ((axes[0], np.ones(len(w), dtype=bool), f"all {len(w)} nodes"),
                            (axes[1], kept, f"after pruning (hits >= {a.cfg.prune_hits}): {int(kept.sum())}")):
        ax.plot(data[:, 0], data[:, 1], "-", color="0.8", lw=0.6)
        ax.scatter(w[mask, 0], w[mask, 1], s=8 + 2 * np.sqrt(a.hits[mask]), c=np.log1p(a.hits[mask]), cmap="viridis")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("gesture style, PC 1")
    axes[0].set_ylabel("PC 2")
    fig.suptitle(f"Fig. 12: associator nodes on {seq.name} (size and colour: hit count)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig13(seq: Sequence, recalled: np.ndarray, path: Path, feature: int = 13) -> Path:
    """The operator's gesture signal and the gesture recalled from the faces alone (Fig. 13)."""
    fig, ax = plt.subplots(figsize=(9, 3))
    t = np.arange(len(seq.features)) / 30.0
    ax.plot(t, seq.features[:, feature], color="0.5", lw=0.8, label="operator (truth)")
    ax.plot(t, recalled[:, feature], lw=1.2, label="recalled from the faces, decoded")
    ax.set_xlabel("s")
    ax.set_ylabel("right forearm y")
    ax.legend(fontsize=8)
    fig.suptitle(f"Fig. 13: {seq.name}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
