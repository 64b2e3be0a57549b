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


AVX512_KERNELS = frozenset({"SkylakeX", "Cooperlake", "SapphireRapids"})  # OpenBLAS's cores with AVX-512 kernels


def blas_kernel() -> str:
    """The kernels numpy's BLAS runs (OpenBLAS's core name, as threadpoolctl reads it), or "unknown". OpenBLAS picks
    them when it loads, by the CPU or by `OPENBLAS_CORETYPE` in the environment: a machine that pins an older core
    there (as the one this project is built on does, against older builds' faults) runs the rollout's GEMMs at
    that core's speed."""
    from threadpoolctl import threadpool_info

    for lib in threadpool_info():
        if lib.get("user_api") == "blas":
            return str(lib.get("architecture") or lib.get("internal_api") or "unknown")
    return "unknown"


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
    # the baseline: the rollout's 20 gate GEMMs alone ((64, p*18 + H) @ (p*18 + H, 4H) float32, what no code around
    # them can avoid), timed in turn with the rollout so that both see the machine at the same speed
    c = dec.config
    x = np.random.default_rng(1).standard_normal((64, c.context_frames * c.n_pose + c.hidden)).astype(np.float32)
    w = np.random.default_rng(2).standard_normal((x.shape[1], 4 * c.hidden)).astype(np.float32)
    gates = np.empty((64, 4 * c.hidden), dtype=np.float32)

    def gemms() -> None:
        for _ in range(20):
            np.matmul(x, w, out=gates)

    roll_us, gemm_us = np.empty(100), np.empty(100)
    for k in range(-5, 100):
        r, g = timeit_us(lambda: dec.rollout(state, zs, 20), 1, warmup=0), timeit_us(gemms, 1, warmup=0)
        if k >= 0:
            roll_us[k], gemm_us[k] = r[0], g[0]
    return {
        "encoder_step_us_p50": pct(enc_us, 50), "encoder_step_us_p99": pct(enc_us, 99),
        "decoder_step_us_p50": pct(dec_us, 50), "decoder_step_us_p99": pct(dec_us, 99),
        "decoder_rollout_ms_p50": pct(roll_us / 1e3, 50), "decoder_rollout_ms_p99": pct(roll_us / 1e3, 99),
        "decoder_rollout_gemm_ms_p50": pct(gemm_us / 1e3, 50),
        "decoder_rollout_over_gemm_p50": round(float(np.median(roll_us) / np.median(gemm_us)), 3),
        "blas_avx512_kernels": float(blas_kernel() in AVX512_KERNELS),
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


def bench_search() -> dict[str, float]:
    """Collision replans of the live pipeline (waving over the ceiling, reaching to the table and across the body),
    with the body-aware search, and the paper's points-in-box search on the same motion as the baseline; a brain tick
    without replan (DESIGN's `tick_ms`), and the same with retargeting, the joint limits and the last line; the
    nearest safe pose of an arm near the boundary (anchored decoding's command there) on the same motion, against
    SLSQP alone."""
    from robot_server.brain import StyleInput
    from robot_server.pipeline import Pipeline, PipelineConfig
    from robot_server.safety import SafetyConfig
    from shared.associator import Associator, AssociatorConfig
    from shared.data.synth_gestures import GestureSynth, Segment, Subject
    from shared.models.bundle import Models
    from shared.process import freeze_heap

    m = Models.load()
    freeze_heap()  # as the live robot's loop does
    rng = np.random.default_rng(0)
    feats = GestureSynth().clip([Segment("wave_both", 6.0), Segment("reach", 8.0)], Subject(), rng,
                                noisy=False).features()
    z = m.gesture_encoder.encode_sequence(feats)
    p = m.decoder.config.context_frames

    def replans(safety: SafetyConfig) -> np.ndarray:
        pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, z.shape[1]))),
                        PipelineConfig.offline(search=True, safety=safety))
        pipe.start(feats[:p], z[p - 1])
        for t in range(p, len(z)):
            pipe.step(StyleInput(z[t], None, pose=feats[t]))
        return np.asarray(pipe.brain.search_ms)

    t_arr = replans(SafetyConfig())
    t_points = replans(SafetyConfig(model="box", guard=False))
    # brain ticks that do not replan: a gesture inside the boundary, all frames fresh
    calm = GestureSynth().clip([Segment("beat", 6.0)], Subject(), rng, noisy=False).features()
    zc = m.gesture_encoder.encode_sequence(calm)
    pipe = Pipeline(m, Associator(AssociatorConfig(sizes=(16, 16, zc.shape[1]))),
                    PipelineConfig.offline(search=True, safety=SafetyConfig()))
    ticks, joints, checks = [], [], []
    for t in range(len(zc)):
        t0 = time.perf_counter_ns()
        out = pipe.brain.tick(StyleInput(zc[t], None))
        t1 = time.perf_counter_ns()
        pipe.joints(out.pose)
        t2 = time.perf_counter_ns()
        if pipe.plan() is None:  # the projection's check after the command, no replan
            ticks.append((t1 - t0) / 1e6)
            joints.append((t2 - t0) / 1e6)
            checks.append((time.perf_counter_ns() - t2) / 1e6)
    k_arr, j_arr, c_arr = np.asarray(ticks[30:]), np.asarray(joints[30:]), np.asarray(checks[30:])
    near_us, near_slsqp_us = nearest_pose_us(feats)
    return {"nearest_pose_us_p50": pct(near_us, 50), "nearest_pose_us_p99": pct(near_us, 99),
            "nearest_pose_slsqp_us_p50": pct(near_slsqp_us, 50), "nearest_pose_slsqp_us_p99": pct(near_slsqp_us, 99),
            "search_ms_p50": pct(t_arr, 50), "search_ms_p99": pct(t_arr, 99),
            "search_ms_max": round(float(t_arr.max()), 3), "search_replans": float(len(t_arr)),
            "search_points_ms_p50": pct(t_points, 50), "search_points_ms_p99": pct(t_points, 99),
            "tick_ms_p50": pct(k_arr, 50), "tick_ms_p99": pct(k_arr, 99),
            "pipeline_tick_ms_p50": pct(j_arr, 50), "pipeline_tick_ms_p99": pct(j_arr, 99),
            "plan_check_ms_p50": pct(c_arr, 50), "plan_check_ms_p99": pct(c_arr, 99)}


def nearest_pose_us(poses: np.ndarray, margin_m: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """The nearest safe pose of every arm whose points come within `margin_m` of the boundary, frame after frame of
    `poses` (raw limb vectors (T, 18)), each solve started from the arm's last answer as the brain does [us]: the
    Newton solve on the walls (with SLSQP where it declines), and SLSQP alone on the same arms."""
    from shared.boundary import DEFAULT_BOUNDARY
    from shared.features import DEFAULT_GEOMETRY, arm_points
    from shared.search import nearest_inside

    near = DEFAULT_BOUNDARY.shrunk(margin_m)
    weights = np.ones(9)
    out: list[list[float]] = [[], []]
    for k, newton in enumerate((True, False)):
        last: list[np.ndarray | None] = [None, None]
        for pose in poses:
            outside = np.asarray(near.outside(arm_points(pose, DEFAULT_GEOMETRY)[:, 1:]).any(axis=(1, 2)))
            for arm in (0, 1):
                if not outside[arm]:
                    last[arm] = None
                    continue
                t0 = time.perf_counter_ns()
                last[arm] = nearest_inside(pose[9 * arm: 9 * arm + 9], arm, DEFAULT_BOUNDARY, DEFAULT_GEOMETRY,
                                           weights, margin_m, start=last[arm], newton=newton)
                out[k].append((time.perf_counter_ns() - t0) / 1e3)
    return np.asarray(out[0]), np.asarray(out[1])


def bench_assoc() -> dict[str, float]:
    """Associator learn and recall per tick with 1k and 10k nodes; artlib's FusionART on the same recall task."""
    from robot_server.brain import BrainConfig
    from shared.associator import Associator, AssociatorConfig

    sharpness = BrainConfig().recall_sharpness
    out: dict[str, float] = {}
    rng = np.random.default_rng(0)
    for n in (1000, 10000):
        a = Associator(AssociatorConfig(sizes=(16, 16, 30), max_nodes=n))
        while a.n < n:  # far-apart random inputs: each one a new node
            a.learn([rng.normal(0, 5, 16), rng.normal(0, 5, 16), rng.normal(0, 5, 30)])
        x = [rng.normal(0, 5, 16), rng.normal(0, 5, 16), rng.normal(0, 5, 30)]
        def learn_once(a: Associator = a, x: list[np.ndarray] = x) -> None:
            a.learn(x)

        def recall_once(a: Associator = a, x: list[np.ndarray] = x) -> None:
            a.recall({"face_operator": x[0], "face_audience": x[1]}, prune=False)  # every node competes: worst case

        def blend_once(a: Associator = a, x: list[np.ndarray] = x, beta: float | None = sharpness) -> None:
            a.recall({"face_operator": x[0], "face_audience": x[1]}, prune=False, sharpness=beta)  # as the robot does

        learn = timeit_us(learn_once, 300)
        recall = timeit_us(recall_once, 300)
        blend = timeit_us(blend_once, 300)
        out[f"assoc_learn_us_{n // 1000}k"] = pct(learn, 50)
        out[f"assoc_recall_us_{n // 1000}k"] = pct(recall, 50)  # the paper's: the best node alone
        out[f"assoc_recall_blend_us_{n // 1000}k"] = pct(blend, 50)
    out.update(fusionart_comparison())
    return out


def fusionart_comparison() -> dict[str, float]:
    """Our ARAM against artlib's FusionART (Fuzzy ART channels) on the identity-set recall task, if artlib is here."""
    try:
        from artlib import FusionART, FuzzyART
    except ImportError:
        return {"fusionart_available": 0.0}
    from experiments.paper import learned_associator, paper_sequences
    from shared.models.bundle import Models

    m = Models.load()
    seqs = paper_sequences(m, max_sequences=2, seconds=30)
    ours_err, theirs_err, ours_us, theirs_us, ours_nodes, theirs_nodes = [], [], [], [], [], []
    for s in seqs:
        assert s.z_f is not None and s.z_a is not None
        t0 = time.perf_counter()
        a = learned_associator(s)
        rec = np.stack([a.recall({"face_operator": s.z_f[t], "face_audience": s.z_a[t]}).vector  # type: ignore[union-attr]
                        for t in range(len(s.z_g))])
        ours_us.append((time.perf_counter() - t0) / len(s.z_g) * 1e6)
        ours_err.append(float(np.sqrt(np.mean((rec - s.z_g) ** 2))))
        ours_nodes.append(a.n)
        modules = [FuzzyART(rho=0.8, alpha=1e-3, beta=1.0) for _ in range(3)]
        fa = FusionART(modules, gamma_values=[1 / 3] * 3, channel_dims=[2 * s.z_f.shape[1], 2 * s.z_a.shape[1],
                                                                           2 * s.z_g.shape[1]])
        data = fa.prepare_data([s.z_f, s.z_a, s.z_g])
        t0 = time.perf_counter()
        fa.fit(data, max_iter=1, verbose=False)
        pred = np.asarray(fa.predict_regression(fa.prepare_data([s.z_f, s.z_a, s.z_g]), target_channels=[2]))
        theirs_us.append((time.perf_counter() - t0) / len(s.z_g) * 1e6)
        # FusionART's cluster centres are restored to the data's own scale (restore_data undoes prepare_data)
        theirs_err.append(float(np.sqrt(np.mean((pred[:, : s.z_g.shape[1]] - s.z_g) ** 2))))
        theirs_nodes.append(fa.n_clusters)
    return {"fusionart_available": 1.0, "aram_recall_rmse": round(float(np.mean(ours_err)), 4),
            "fusionart_recall_rmse": round(float(np.mean(theirs_err)), 4),
            "aram_learn_recall_us_per_frame": round(float(np.mean(ours_us)), 1),
            "fusionart_learn_recall_us_per_frame": round(float(np.mean(theirs_us)), 1),
            "aram_nodes": float(np.mean(ours_nodes)), "fusionart_nodes": float(np.mean(theirs_nodes))}


def bench_transport() -> dict[str, float]:
    """Operator publish -> robot use through the real processes, beside raw Zenoh ping-pong in this run."""
    from experiments.transport import measure_transport

    return measure_transport()


def bench_tracker() -> dict[str, float]:
    """The camera tracker on a real video at 640x360, and capture -> command through the real processes."""
    from experiments.tracker_bench import bench_tracker as measure

    return measure()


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


def bench_fuzz(n: int = 100_000) -> dict[str, float]:
    """The wire decoder against random bytes and mutations of valid frames: only WireError may come out."""
    from shared.wire import StyleFrame, WireError

    rng = np.random.default_rng(0)
    good = StyleFrame("default", 1, 5, 123, rng.normal(size=30), rng.normal(size=16), rng.normal(size=18)).encode()
    accepted = rejected = 0
    t0 = time.perf_counter()
    for k in range(n):
        if k % 2:
            data = rng.integers(0, 256, int(rng.integers(0, 400)), dtype=np.uint8).tobytes()
        else:
            raw = bytearray(good)
            for _ in range(int(rng.integers(1, 9))):
                raw[int(rng.integers(len(raw)))] = int(rng.integers(256))
            data = bytes(raw[: int(rng.integers(1, len(raw) + 1))]) if rng.random() < 0.3 else bytes(raw)
        try:
            StyleFrame.decode(data, "default", {"z_g": 30, "z_f": 16})
            accepted += 1
        except WireError:
            rejected += 1
    seconds = time.perf_counter() - t0
    return {"fuzz_inputs": float(n), "fuzz_rejected": float(rejected), "fuzz_accepted": float(accepted),
            "fuzz_us_per_input": round(seconds / n * 1e6, 2)}


GROUPS: dict[str, Bench] = {"models": bench_models, "train": bench_train, "search": bench_search,
                            "assoc": bench_assoc, "transport": bench_transport, "fuzz": bench_fuzz,
                            "tracker": bench_tracker}
