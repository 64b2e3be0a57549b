"""`plbm-train`: train the gesture encoder and decoder, and the face encoder; write checkpoints and a report."""

from __future__ import annotations

import json
import re
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import tyro
from tqdm import tqdm

from shared.data.clip import Clip
from shared.data.load import load_clips
from shared.data.splits import VALIDATION_EVERY, split_of
from shared.data.synth_faces import EXPRESSIONS, FaceSynth, Identity
from shared.data.synth_gestures import gesture_corpus
from shared.errors import PlbmError
from shared.face_features import NUM_FACE_FEATURES, face_features
from shared.features import mirror
from shared.models.decoder import Decoder
from shared.models.encoder import FRAME_HZ, Encoder
from shared.models.fit_decoder import DecoderTrainConfig, Sequences, fit_decoder, validate
from shared.models.fit_encoder import EncoderTrainConfig, fit_encoder, objective, repooled
from shared.models.rbm import RBMConfig
from shared.process import cli_main


@dataclass
class TrainConfig:
    """What `plbm-train` trains on and where it writes."""

    data: list[Path] = field(default_factory=list)  # real clips (files or folders), e.g. ../shared/data/bandai
    synthetic: bool = True  # include the built-in synthetic corpus
    synthetic_clips: int = 24  # clips of the synthetic corpus (about 38 s each)
    mirror: bool = True  # mirroring augmentation (left/right swap), as the paper doubles its data
    val_every: int = VALIDATION_EVERY  # one real take in k (by a hash of its name) is held out for validation
    # test takes (shared/data/splits.py: held-out styles, non-Bandai recordings) are never trained or validated on
    out: Path = Path("runs/train")  # checkpoints, report.json and curves.png go here
    name: str = "gesture"  # checkpoint base name: <name>.encoder.npz, <name>.decoder.npz
    face: bool = True  # also train the face encoder (face.encoder.npz)
    search: bool = True  # pick encoder sizes by objective (28) on validation data
    encoder_from: str | None = None  # reuse this checkpoint's gesture encoder, with the pooling configured below
    decoder_from: str | None = None  # reuse this checkpoint's decoder untrained (with --encoder-from: a repooled pair)
    seed: int = 0  # the built-in synthetic corpora: the gestures' (with --synthetic) and the faces'
    encoder: EncoderTrainConfig = EncoderTrainConfig()
    decoder: DecoderTrainConfig = DecoderTrainConfig()


# Candidates for the encoder's hyper-parameter search: (N1, N2, sparsity target of the temporal layer).
SEARCH_GRID: tuple[tuple[int, int, float], ...] = ((32, 30, 0.2), (32, 16, 0.2), (48, 30, 0.1), (24, 30, 0.3))


def gesture_label(name: str) -> str:
    """The gesture of a Bandai-style file name (`dataset-2_wave-right-hand_normal_001` -> `wave-right-hand`)."""
    m = re.match(r"dataset-\d+_([^_]+)_", name)
    return m.group(1) if m else name


def labelled(clips: list[Clip]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Feature sequences and per-frame integer labels (synthetic styles, or a real clip's gesture name)."""
    names = sorted({gesture_label(c.name) for c in clips if c.labels is None})
    feats, labels = [], []
    for c in clips:
        feats.append(c.features())
        labels.append(c.labels if c.labels is not None else np.full(c.frames, 100 + names.index(gesture_label(c.name))))
    return feats, labels


def face_corpus(seed: int, identities: int = 30, seconds: float = 30.0, fps: float = FRAME_HZ
                ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Synthetic face feature sequences with (identity, expression) labels."""
    rng = np.random.default_rng(seed)
    synth = FaceSynth(fps=fps)
    feats, labels = [], []
    n = int(seconds * fps)
    for k in range(identities):
        ident = Identity.sample(rng)
        parts = rng.integers(0, len(EXPRESSIONS), size=5)
        expr = np.repeat(parts, n // 5 + 1)[:n]
        stream = synth.stream(ident, expr, rng, talking=bool(rng.random() < 0.5))
        feats.append(face_features(stream.landmarks))
        labels.append(k * len(EXPRESSIONS) + expr)
    return feats, labels


def train_encoder(train: list[np.ndarray], val: list[np.ndarray], val_labels: list[np.ndarray],
                  cfg: EncoderTrainConfig, search: bool, desc: str) -> tuple[Encoder, list[dict[str, Any]]]:
    """Train one encoder, or a small grid scored by objective (28), keeping the best."""
    grid = SEARCH_GRID if search else ((cfg.spatial.n_hidden, cfg.temporal.n_hidden, cfg.temporal.sparsity_target),)
    best: tuple[float, Encoder] | None = None
    rows = []
    for n1, n2, sparsity in tqdm(grid, desc=f"{desc} encoder search", leave=False, disable=len(grid) == 1):
        c = replace(cfg, spatial=replace(cfg.spatial, n_hidden=n1),
                    temporal=replace(cfg.temporal, n_hidden=n2, sparsity_target=sparsity))
        enc = fit_encoder(train, c)
        score = objective(enc, val, val_labels)
        rows.append({"n_spatial": n1, "n_temporal": n2, "sparsity_target": sparsity, **score})
        if best is None or score["objective"] < best[0]:
            best = (score["objective"], enc)
    assert best is not None
    return best[1], rows


def run(cfg: TrainConfig) -> dict[str, Any]:
    """Train everything `cfg` asks for; returns the report (also written to `<out>/report.json`)."""
    t_start = time.perf_counter()
    cfg.out.mkdir(parents=True, exist_ok=True)
    train_clips: list[Clip] = []
    val_clips: list[Clip] = []
    test_names: list[str] = []
    sources = []
    if cfg.synthetic:
        train_clips += gesture_corpus(seed=cfg.seed, n_clips=cfg.synthetic_clips)
        val_clips += gesture_corpus(seed=cfg.seed + 1000, n_clips=max(cfg.synthetic_clips // 4, 2))
        sources.append(f"synthetic gesture corpus (seed {cfg.seed}, {cfg.synthetic_clips} clips)")
    if cfg.data:
        real = load_clips(list(cfg.data), fps=FRAME_HZ)
        for c in real:
            split = split_of(c.name, cfg.val_every)
            if split == "test":
                test_names.append(c.name)
            else:
                (val_clips if split == "validation" else train_clips).append(c)
        sources.append(f"{len(real) - len(test_names)} real clips (test takes excluded: {len(test_names)})")
    if not train_clips:
        raise PlbmError("nothing to train on: give --data or keep --synthetic")
    train_feats, _ = labelled(train_clips)
    val_feats, val_labels = labelled(val_clips)
    if cfg.mirror:
        train_feats = train_feats + [mirror(f) for f in train_feats]

    search_rows: list[dict[str, Any]] = []
    if cfg.encoder_from is not None:
        # its weights as trained; the pooling as configured (`--encoder.encoder.pooling`), statistics refit
        enc = repooled(Encoder.from_checkpoint(cfg.encoder_from), cfg.encoder.encoder, train_feats)
    else:
        enc, search_rows = train_encoder(train_feats, val_feats, val_labels, cfg.encoder, cfg.search, "gesture")
    val_objective = objective(enc, val_feats, val_labels)
    std = enc.input_std

    def sequences(feats: list[np.ndarray]) -> Sequences:
        return Sequences([std.apply(f) for f in feats], [enc.encode_sequence(f) for f in feats])

    train_seq, val_seq = sequences(train_feats), sequences(val_feats)
    windows_per_step = cfg.decoder.batch_size
    bar = tqdm(total=cfg.decoder.steps, desc="decoder", unit="step")
    last_val: dict[str, float] = {}

    def progress(step: int, loss: float, val: dict[str, float] | None) -> None:
        if val:
            last_val.update(val)
        bar.set_postfix(loss=f"{loss:.3f}", val=f"{next(iter(last_val.values()), float('nan')):.3f}")
        bar.update(1)

    t_dec = time.perf_counter()
    if cfg.decoder_from is not None:  # as it is: its validation figures on these styles, the curve one row long
        dec = Decoder.from_checkpoint(cfg.decoder_from)
        hi = cfg.decoder.rollout_frames[1]
        val = validate(dec, val_seq, dec.config.context_frames, hi, 24, cfg.decoder.band_frames)
        curve = [{"step": 0, "loss": float("nan"), "rollout_frames": 0, **{f"val_{k}": v for k, v in val.items()}}]
    else:
        dec, curve = fit_decoder(train_seq, val_seq, std, cfg.decoder, progress)
    bar.close()
    dec_seconds = max(time.perf_counter() - t_dec, 1e-9)

    face_rows: list[dict[str, Any]] = []
    if cfg.face:
        f_train, _ = face_corpus(cfg.seed + 7)
        f_val, f_val_labels = face_corpus(cfg.seed + 8, identities=8)
        face_cfg = replace(cfg.encoder, encoder=replace(cfg.encoder.encoder, n_inputs=NUM_FACE_FEATURES),
                           spatial=RBMConfig(n_hidden=32, hidden="binary", epochs=10, lr=0.002),
                           temporal=RBMConfig(n_hidden=16, hidden="relu", epochs=10, lr=0.001, sparsity_target=0.2))
        face_enc, face_rows = train_encoder(f_train, f_val, f_val_labels, face_cfg, False, "face")
        face_enc.meta = {"data": "synthetic faces (30 identities x 7 expressions)", "seed": cfg.seed,
                         "objective": objective(face_enc, f_val, f_val_labels)}
        face_enc.save(cfg.out / "face.encoder.npz")

    minutes = (time.perf_counter() - t_start) / 60
    trained_on = "; ".join(sources)
    val_names = [c.name for c in val_clips]
    meta = {"data": trained_on, "seed": cfg.seed, "validation_takes": val_names, "test_takes": test_names,
            "train_minutes": round(minutes, 2),
            "val": curve[-1], "licence_note": _licence(cfg)}
    enc.meta = {**meta, "objective": val_objective}
    dec.meta = meta if cfg.decoder_from is None else {**dec.meta, "decoder_from": cfg.decoder_from, "paired": meta}
    enc.save(cfg.out / f"{cfg.name}.encoder.npz")
    dec.save(cfg.out / f"{cfg.name}.decoder.npz")
    total_windows = sum(r["rollout_frames"] for r in curve) * windows_per_step
    report = {
        "data": trained_on, "train_takes": len(train_clips), "validation_takes": val_names, "test_takes": test_names,
        "train_minutes": round(minutes, 2), "decoder_seconds": round(dec_seconds, 1),
        "train_windows_per_s": (round(cfg.decoder.steps * windows_per_step / dec_seconds, 1)
                                if cfg.decoder_from is None else 0.0),
        "train_frames_per_s": round(total_windows / dec_seconds, 1),
        "encoder_search": search_rows, "encoder_objective": val_objective, "face_encoder": face_rows,
        "decoder_final": {k: v for k, v in curve[-1].items() if k.startswith("val_")},
        "config": json.loads(json.dumps(asdict(cfg), default=str)),
    }
    (cfg.out / "report.json").write_text(json.dumps(report, indent=2))
    _plot_curves(curve, cfg.out / "curves.png")
    return report


def _licence(cfg: TrainConfig) -> str:
    if any("bandai" in str(p).lower() for p in cfg.data):
        return ("trained in part on the Bandai Namco Research Motion Dataset (CC BY-NC 4.0, (c) 2022 Bandai Namco "
                "Research Inc.): non-commercial use only")
    return "trained on the built-in synthetic data only"


def _plot_curves(curve: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in curve]
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(steps, [r["loss"] for r in curve], lw=0.6, alpha=0.6, label="train loss (DTW-aligned)")
    val_key, base_key, label, base_label = (
        ("val_mse_lost", "val_mse_lost_hold", "validation raw MSE on lost frames (anchored)", "holding the last pose")
        if "val_mse_lost" in curve[-1] else
        ("val_mse_dtw", "val_mse_dtw_mean_pose", "validation DTW-MSE (free-running)", "mean-pose predictor"))
    vs = [(r["step"], r[val_key]) for r in curve if val_key in r]
    if vs:
        ax.plot(*zip(*vs, strict=True), "o-", label=label)
        ax.axhline(curve[-1][base_key], color="0.5", ls="--", label=base_label)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-train`."""
    def body() -> None:
        cfg = tyro.cli(TrainConfig, args=argv, prog="plbm-train", description=__doc__)
        report = run(cfg)
        print(json.dumps({k: report[k] for k in ("data", "train_minutes", "train_windows_per_s", "decoder_final",
                                                  "encoder_objective")}, indent=2))
        print(f"wrote {cfg.out}/{cfg.name}.encoder.npz, {cfg.name}.decoder.npz, report.json, curves.png")

    return cli_main("plbm-train", body, blas_threads=None)  # torch sets its own threads (--decoder.threads)


if __name__ == "__main__":
    raise SystemExit(main())

