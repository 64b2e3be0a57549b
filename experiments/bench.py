"""`plbm-lab bench`: speed figures of every hot path, each beside what it is compared with, measured in one run."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

Bench = Callable[[], dict[str, float]]


def timeit_us(fn: Callable[[], object], n: int, warmup: int = 20) -> np.ndarray:
    """Wall time of n calls [µs], after a warm-up."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[k] = (time.perf_counter_ns() - t0) / 1e3
    return out


def pct(samples: np.ndarray, q: float) -> float:
    """A percentile, rounded for printing."""
    return round(float(np.percentile(samples, q)), 3)


def bench_models() -> dict[str, float]:
    """Encoder step (one frame in, one style out), decoder step (batch 1), batched rollout 64 x 20."""
    from shared.data.synth_gestures import gesture_corpus
    from shared.models.bundle import Models

    m = Models.load()
    feats = gesture_corpus(seed=5, n_clips=1)[0].features()
    stream = m.gesture_encoder.stream()
    it = iter(np.tile(feats, (4, 1)))
    enc_us = timeit_us(lambda: stream.push(next(it)), 2000)
    dec = m.decoder
    state = dec.init_state(dec.pose_std.apply(feats[:5]))
    z = np.zeros(dec.config.n_style)
    dec_us = timeit_us(lambda: dec.step(state, z), 2000)
    zs = np.random.default_rng(0).normal(size=(64, dec.config.n_style))
    roll_us = timeit_us(lambda: dec.rollout(state, zs, 20), 100, warmup=5)
    return {
        "encoder_step_us_p50": pct(enc_us, 50), "encoder_step_us_p99": pct(enc_us, 99),
        "decoder_step_us_p50": pct(dec_us, 50), "decoder_step_us_p99": pct(dec_us, 99),
        "decoder_rollout_ms_p50": pct(roll_us / 1e3, 50), "decoder_rollout_ms_p99": pct(roll_us / 1e3, 99),
    }


def bench_train() -> dict[str, float]:
    """Decoder training throughput with the default config (a short run), and the shipped checkpoint's train time."""
    from shared.features import Standardizer
    from shared.models.bundle import Models
    from shared.models.fit_decoder import DecoderTrainConfig, Sequences, fit_decoder

    m = Models.load()
    rng = np.random.default_rng(0)
    cfg = DecoderTrainConfig(steps=20, rollout_frames=(90, 90))
    poses = [rng.normal(size=(400, 18)) for _ in range(4)]
    styles = [rng.normal(size=(400, m.decoder.config.n_style)) for _ in range(4)]
    data = Sequences(poses, styles)
    t0 = time.perf_counter()
    fit_decoder(data, data, Standardizer(np.zeros(18), np.ones(18)), cfg)
    seconds = time.perf_counter() - t0
    return {"train_windows_per_s": round(cfg.steps * cfg.batch_size / seconds, 1),
            "train_minutes": float(m.decoder.meta.get("train_minutes", float("nan")))}


GROUPS: dict[str, Bench] = {"models": bench_models, "train": bench_train}


def run(only: list[str] | None = None) -> dict[str, float]:
    """Run the benchmark groups (all, or the named ones); one flat dict of figures."""
    unknown = set(only or []) - set(GROUPS)
    if unknown:
        from shared.errors import ConfigError

        raise ConfigError(f"unknown benchmark group(s) {sorted(unknown)}; known: {sorted(GROUPS)}")
    out: dict[str, float] = {}
    for name, fn in GROUPS.items():
        if not only or name in only:
            out.update(fn())
    return out
