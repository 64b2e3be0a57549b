"""Coping with decoupling using the associator (§4.2, Fig. 12-13): learn the three channels, prune, recall the
gesture from the faces alone, decode it, and compare it with the truth and with B."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from experiments.paper import Sequence, brain_signal, five_numbers, learned_associator, score, write_outputs
from robot_server.brain import BrainConfig
from shared.associator import Associator
from shared.boundary import UNBOUNDED
from shared.models.bundle import Models

SIGNALS = ("recalled", "random_node", "B")


def recalled_styles(a: Associator, seq: Sequence) -> np.ndarray:
    """The gesture style recalled at every frame from the operator's and the audience's faces (eq. 22-24)."""
    assert seq.z_f is not None and seq.z_a is not None
    out = []
    for t in range(len(seq.z_g)):
        r = a.recall({"face_operator": seq.z_f[t], "face_audience": seq.z_a[t]}, "gesture")
        assert r is not None
        out.append(r.vector)
    return np.asarray(out)


def decode_styles(models: Models, seq: Sequence, styles: np.ndarray) -> np.ndarray:
    """The brain decoding a given style per frame (all frames 'fresh' with that style), unbounded."""
    forced = Sequence(seq.name, seq.features, styles, None, None)
    cfg = BrainConfig(learn=False, search=False, hold_s=1e9, rest_s=1e9)
    return brain_signal(models, forced, np.ones(len(styles), dtype=bool), cfg, boundary=UNBOUNDED)[0]


def run_association(models: Models, seqs: list[Sequence], replicas: int = 5, seed: int = 0,
                    out: Path = Path("runs/associator"), progress: bool = True) -> dict[str, Any]:
    """The experiment; replicas draw different random nodes for the baseline."""
    seqs = [s for s in seqs if s.z_f is not None]
    rows: list[dict[str, Any]] = []
    nodes = []
    example = None
    for seq in tqdm(seqs, desc="associator", disable=not progress, leave=False):
        a = learned_associator(models, seq)
        st = a.stats()
        nodes.append(st)
        z_rec = recalled_styles(a, seq)
        rec = decode_styles(models, seq, z_rec)
        b = decode_styles(models, seq, seq.z_g)
        kept = np.nonzero(a.hits >= a.cfg.prune_hits)[0]
        for r in range(replicas):
            rng = np.random.default_rng(seed + r)
            z_rand = np.repeat(a.weights("gesture")[rng.choice(kept)][None], len(seq.z_g), axis=0)
            signals = {"recalled": rec, "random_node": decode_styles(models, seq, z_rand), "B": b}
            for name, sig in signals.items():
                vs_b = score(sig, b, models)
                rows.append({"sequence": seq.name, "replica": r, "signal": name, **score(sig, seq.features, models),
                             "mse_dtw_vs_B": vs_b["mse_dtw"], **{k: v for k, v in st.items()}})
        if example is None:
            example = (seq, a, rec, z_rec)
    metrics = ("mse_dtw", "mse_dtw_vs_B", "jerk", "ldlj", "sparc")
    results = {name: {m: five_numbers([r[m] for r in rows if r["signal"] == name]) for m in metrics}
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
    med = {s: results[s]["mse_dtw"]["median"] for s in SIGNALS}
    return write_outputs(out, "associator", {
        "results": results, "pruning": pruning, "replicas": replicas, "sequences": [s.name for s in seqs],
        "files": files, "checks": {"recalled_beats_random_node": med["recalled"] < med["random_node"],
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
