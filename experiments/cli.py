"""`plbm-lab`: the demo launcher, the paper's experiments, benchmarks and data reports."""

from __future__ import annotations

import functools
import inspect
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tyro

from shared.process import check_writable, cli_main

JsonFlag = Annotated[bool, tyro.conf.arg(name="json")]


def datastats(data: list[Path] | None = None, out: Path = Path("docs"), seed: int = 0, json_out: JsonFlag = False
              ) -> None:
    """Compare the synthetic corpus with real clips: limb ratios, wrist speeds, hands above the shoulder, jerk.

    Args:
        data: real clips (files or folders); e.g. ../shared/data/bandai.
        out: folder for the PNG stick figures and histogram.
        seed: seed of the synthetic corpus.
        json_out: print the statistics as JSON.
    """
    from experiments.datastats import markdown_table, motion_stats, speed_histogram
    from experiments.stickfigure import style_sheet
    from shared.data.load import load_clips
    from shared.data.synth_gestures import STYLES, GestureSynth, Segment, Subject, gesture_corpus

    stats = [motion_stats("synthetic", gesture_corpus(seed=seed)),
             motion_stats("synthetic, no sensor noise", gesture_corpus(seed=seed, noisy=False))]
    if data:
        stats.append(motion_stats("real: " + ", ".join(p.name for p in data), load_clips(list(data), fps=30.0)))
    rng = np.random.default_rng(seed)
    synth = GestureSynth()
    style_sheet({s: synth.clip([Segment(s, 4.0)], Subject(), rng).joints for s in STYLES},
                out / "synthetic_styles.png", "synthetic styles: front and side views, 6 poses over 4 s")
    speed_histogram(stats, out / "wrist_speed.png")
    if json_out:
        print(json.dumps([s.row() for s in stats], indent=2))
    else:
        print(markdown_table(stats))


def reconstruct(paths: Annotated[tuple[Path, ...], tyro.conf.Positional] = (), models: str = "default",
                out: Path = Path("runs/reconstruct"), json_out: JsonFlag = False, seed: int = 0) -> None:
    """Encode every window of each clip and decode free-running from the styles alone (signal B against truth A).

    Args:
        paths: clips (files or folders); the synthetic test sequences (identity + expression sets) when omitted.
        models: shipped checkpoint name or a path prefix (runs/train/gesture).
        out: folder for the Fig. 11 PNGs.
        json_out: print the per-clip metrics and their mean as JSON.
        seed: seed of the synthetic test sequences and figures.
    """
    from experiments import reconstruct as rec
    from shared.data.load import load_clips
    from shared.data.scenarios import expression_set, identity_set
    from shared.models.bundle import Models

    m = Models.load(models)
    if paths:
        named = [(c.name, c.features()) for c in load_clips(list(paths), fps=30.0)]
    else:
        scenes = identity_set(seed=seed + 100) + expression_set(seed=seed + 200)
        named = [(s.name, s.gesture.features()) for s in scenes]
    rows = []
    for name, feats in named:
        _, metrics = rec.reconstruct(feats, m)
        rows.append({"file": name, **metrics})
    figs: dict[str, Any] = {**rec.transition_figure(m.gesture_encoder, out / "fig11b_transition.png", seed=seed)}
    if m.anchored is not None:  # the same change of gesture, decoded in anchored mode: every frame, and half of them
        figs["transition_delay_frames_anchored"] = rec.anchored_transition_delay(m, seed=seed)
        figs["transition_delay_frames_anchored_p50"] = rec.anchored_transition_delay(m, seed=seed, p_connect=0.5)
    rec.decoded_styles_figure(m.gesture_encoder, m.decoder, out / "fig11c_decoded_styles.png", seed=seed)
    result: dict[str, Any] = {"clips": rows, "mean": rec.summarize(rows), "models": models, **figs,
                              "files": {"fig11b": str(out / "fig11b_transition.png"),
                                        "fig11c": str(out / "fig11c_decoded_styles.png")}}
    (out / "reconstruct.json").write_text(json.dumps(result, indent=2))
    if json_out:
        print(json.dumps(result, indent=2))
        return
    print(f"{'clip':48s} {'frames':>6s} {'mse':>7s} {'mse_dtw':>8s} {'lag':>5s} {'mean-pose':>9s} {'jerk A':>7s} "
          f"{'jerk B':>7s}")
    for r in [*rows, {"file": "mean", "frames": 0, **result["mean"]}]:
        print(f"{r['file'][:48]:48s} {r['frames']:6d} {r['mse']:7.3f} {r['mse_dtw']:8.3f} {r['lag_frames']:5.1f} "
              f"{r['mse_dtw_mean_pose']:9.3f} {r['jerk_truth']:7.3f} {r['jerk_decoded']:7.3f}")
    print(f"DTW-MSE / mean-pose DTW-MSE = {result['mean']['mse_dtw_over_mean_pose']:.3f}; "
          f"encoder transition delay {figs['transition_delay_frames']} frames"
          + (f" (anchored: {figs['transition_delay_frames_anchored']})" if m.anchored is not None else "")
          + f"; figures in {out}")


def bench(only: list[str] | None = None, json_out: JsonFlag = False) -> None:
    """Speed figures of the hot paths (targets: docs/benchmarks.md), with their baselines measured in the same run.

    Args:
        only: run only these groups.
        json_out: print one flat JSON object, metric name -> number.
    """
    from experiments.bench import blas_kernel, run

    forced = os.environ.get("OPENBLAS_CORETYPE")
    print(f"bench: numpy's BLAS runs OpenBLAS's {blas_kernel()} kernels"
          + (f" (OPENBLAS_CORETYPE={forced} in the environment)" if forced else ""), file=sys.stderr)
    figures = run(only)
    if json_out:
        print(json.dumps(figures, indent=2))
    else:
        for k, v in figures.items():
            print(f"{k:32s} {v}")


def demo(duration_s: float = 20.0, loss_rate: float = 0.3, out: Path | None = None, seed: int = 0,
         video: bool = True, decouple: str = "12-16", skeleton: str = "synthetic", face: str = "auto",
         view: Literal["off", "web"] = "off", view_port: int = 9090, mirrored: bool = False,
         decoder_mode: Literal["style", "anchored"] | None = None, json_out: JsonFlag = False) -> None:
    """Launch robot server, netem and operator client on loopback, run a short session, print the summary.

    Args:
        duration_s: how long the operator sends frames [s].
        loss_rate: netem's Bernoulli loss rate.
        out: the session folder (default runs/demo-<time>/).
        seed: scenario and loss seed.
        video: render the robot into <out>/robot.mp4.
        decouple: the operator's decoupling schedule (seconds), so the session shows recall too.
        skeleton: the operator: synthetic, camera[:INDEX] or video:PATH (MediaPipe; a video loops for the session
            and the tracked images are drawn into <out>/preview.mp4), file:PATH.
        face: the operator's face source (auto: the skeleton's camera or video, else synthetic).
        view: web serves the robot's live page (rerun's web viewer) and prints its URL.
        view_port: the page's port (its data stream takes the next one).
        mirrored: the camera's images are mirrored (a selfie view): the operator flips them back
            (`plbm-operator --tracker.mirrored`).
        decoder_mode: the robot's --decoder.mode (default: the robot's own, anchored).
        json_out: print the summary as JSON.
    """
    from experiments.demo import print_summary, run_demo

    robot_args = ("--decoder.mode", decoder_mode) if decoder_mode else ()
    summary = run_demo(duration_s, loss_rate, out, seed, video, decouple, robot_args, skeleton=skeleton, face=face,
                       view=view, view_port=view_port, mirrored=mirrored,
                       log=print if not json_out else (lambda *_: None))
    if json_out:
        print(json.dumps(summary, indent=2))
    else:
        print_summary(summary)


def _table(results: dict[str, Any], metrics: tuple[str, ...], key: str | None = None) -> None:
    head = f"{'signal':14s}" + (f"{key:>8s}" if key else "") + "".join(f"{m:>28s}" for m in metrics)
    print(head + "\n" + "-" * len(head))
    for name, per in results.items():
        groups = per.items() if key else [("", per)]
        for k, stats in groups:
            cells = "".join(f"{stats[m]['median']:.4g} [{stats[m]['q1']:.3g}, {stats[m]['q3']:.3g}]".rjust(28)
                            for m in metrics if m in stats)
            print(f"{name:14s}" + (f"{k:>8s}" if key else "") + cells)


def _emit(result: dict[str, Any], json_out: bool, metrics: tuple[str, ...], key: str | None = None,
          extra: tuple[str, ...] = ()) -> None:
    """An experiment's result: all of it as JSON, or its table, its checks and its files."""
    if json_out:
        print(json.dumps(result, indent=2))
        return
    _table(result["results"], metrics, key)
    for line in extra:
        print(line)
    print(json.dumps(result["checks"]), "\nfiles:", json.dumps(result["files"]))


def _check_run(replicas: int, max_sequences: int | None = None, seconds: float | None = None,
               p_connect: tuple[float, ...] = (), sequences_flag: str = "--max-sequences") -> None:
    """The experiments' common flags, checked before anything loads."""
    from shared.errors import ConfigError, require_positive

    if replicas < 1:
        raise ConfigError(f"--replicas must be at least 1, got {replicas}")
    if max_sequences is not None and max_sequences < 1:
        raise ConfigError(f"{sequences_flag} must be at least 1, got {max_sequences}")
    require_positive("--seconds", seconds, "use whole sequences")
    bad = [p for p in p_connect if not 0.0 < p <= 1.0]
    if bad:
        raise ConfigError(f"--p-connect values must lie in (0, 1], got {bad}")


def _sequences(data: tuple[Path, ...], max_sequences: int | None, seconds: float | None, seed: int, models: str
               ) -> Any:
    from experiments.paper import paper_sequences
    from shared.models.bundle import Models
    from shared.process import freeze_heap

    m = Models.load(models)
    seqs = paper_sequences(m, list(data) or None, max_sequences=max_sequences, seconds=seconds, seed=seed)
    freeze_heap()  # the models and sequences stay: the replans the experiments time are not paused by collections
    return m, seqs


def _test_and_validation(data: tuple[Path, ...], validation: tuple[Path, ...], max_sequences: int | None,
                         seconds: float | None, seed: int, models: str) -> Any:
    """The models, the test sequences and the validation sequences the baselines are tuned on."""
    from experiments.paper import validation_sequences

    m, seqs = _sequences(data, max_sequences, seconds, seed, models)
    return m, seqs, validation_sequences(m, list(validation) or None, seed, seconds=seconds)


def dropout(data: tuple[Path, ...] = (), validation: tuple[Path, ...] = (),
            p_connect: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9), replicas: int = 5,
            seed: int = 0, out: Path = Path("runs/dropout"), max_sequences: int | None = None,
            seconds: float | None = None, models: str = "default", json_out: JsonFlag = False) -> None:
    """§4.3: signals A-E and the pose-streaming baselines against P(connect) (Fig. 14-15, the frontier).

    Args:
        data: test clips instead of the built-in test sequences (they have no faces, so no signal C); every one is
            used unless --max-sequences says otherwise.
        validation: clips the baselines are tuned on (never a test clip); the synthetic validation sets by default.
        p_connect: the connection probabilities.
        replicas: seeded Bernoulli masks per sequence and P.
        seed: seed of the masks and the synthetic sequences.
        out: folder for JSON, CSV and PNG.
        max_sequences: use only the first N test sequences.
        seconds: trim each sequence (reduced runs).
        models: checkpoint name or path prefix.
        json_out: print the result as JSON.
    """
    from experiments.dropout import run_dropout

    _check_run(replicas, max_sequences, seconds, tuple(p_connect))
    m, seqs, val = _test_and_validation(data, validation, max_sequences, seconds, seed, models)
    result = run_dropout(m, seqs, val, tuple(p_connect), replicas, seed, out, progress=not json_out)
    _emit(result, json_out, ("mse", "mse_dtw", "lag_frames", "jerk"), key="P")


def predictability(data: tuple[Path, ...] = (), fit: tuple[Path, ...] = (), p_connect: float = 0.5,
                   replicas: int = 2, lags: int = 8, seed: int = 0, out: Path = Path("runs/predictability"),
                   max_sequences: int | None = None, seconds: float | None = None, models: str = "default",
                   json_out: JsonFlag = False) -> None:
    """What the anchored targets ask of a gap fill on these clips, and what prediction can give: where the anchored
    command's jerk sits (frames received, a gap, a return) and how a linear predictor fitted on the clips themselves
    (a bound, not a method) predicts the received poses against the best of the gap fill's Kalman filters.

    Args:
        data: clips instead of the built-in test sequences; every one is used unless --max-sequences.
        fit: other clips (never these): the predictor fitted on them too, scored on `data`.
        p_connect: the connection probability of the jerk's split.
        replicas: seeded Bernoulli masks per sequence.
        lags: poses the fitted predictor takes.
        seed: seed of the masks and the synthetic sequences.
        out: folder for JSON and CSV.
        max_sequences: use only the first N sequences.
        seconds: trim each sequence (reduced runs).
        models: checkpoint name or path prefix.
        json_out: print the result as JSON.
    """
    from experiments.predictability import run_predictability
    from shared.errors import ConfigError

    _check_run(replicas, max_sequences, seconds, (p_connect,))
    if lags < 1:
        raise ConfigError(f"--lags must be at least 1, got {lags}")
    m, seqs = _sequences(data, max_sequences, seconds, seed, models)
    others = None
    if fit:
        from experiments.paper import paper_sequences

        others = paper_sequences(m, list(fit), max_sequences=None, seconds=seconds, seed=seed)
        if {s.name for s in others} & {s.name for s in seqs}:
            raise ConfigError("--fit clips must not be the scored clips (--data)")
    result = run_predictability(m, seqs, p_connect, replicas, seed, lags, others, out)
    if json_out:
        print(json.dumps(result, indent=2))
        return
    for name, shares in result["results"]["jerk_share"].items():
        print(f"jerk at P {p_connect} of {name}: " + ", ".join(f"{k} {v:.1%}" for k, v in shares.items()))
    for h, row in result["results"]["horizons"].items():
        fitted = (f"; fitted on the --fit clips {row['fitted_over_kalman_l1']:.3f} x (L1), "
                  f"{row['fitted_over_kalman_mse']:.3f} x (squared)" if "fitted_over_kalman_l1" in row else "")
        print(f"{h} tick(s) ahead: the bound fitted on these clips has {row['oracle_over_kalman_l1']:.3f} x the best "
              f"bank filter's error (L1), {row['oracle_over_kalman_mse']:.3f} x (squared){fitted}")


def collision(data: tuple[Path, ...] = (), replicas: int = 5, seed: int = 0, out: Path = Path("runs/collision"),
              max_sequences: int | None = None, seconds: float | None = None, models: str = "default",
              json_out: JsonFlag = False) -> None:
    """§4.4: PLBM unconstrained, PLBM + EA search, imitation + reactive clamp with the default boundary (Fig. 16-17).

    Args:
        data: test clips instead of the built-in test sequences; every one is used unless --max-sequences.
        replicas: search seeds per sequence.
        seed: base seed.
        out: folder for JSON, CSV and PNG.
        max_sequences: use only the first N test sequences.
        seconds: trim each sequence (reduced runs).
        models: checkpoint name or path prefix.
        json_out: print the result as JSON.
    """
    from experiments.collision import run_collision

    _check_run(replicas, max_sequences, seconds)
    m, seqs = _sequences(data, max_sequences, seconds, seed, models)
    result = run_collision(m, seqs, replicas, seed, out=out, progress=not json_out)
    _emit(result, json_out, ("jerk", "mse", "crossings_pre_clamp", "executed_collision_points", "contacts_self"),
          extra=(json.dumps(result["search"]),))


def follow(data: tuple[Path, ...] = (), validation: tuple[Path, ...] = (),
           p_connect: tuple[float, ...] = (1.0, 0.7, 0.5, 0.3), replicas: int = 1, seed: int = 0,
           out: Path = Path("runs/follow"), max_sequences: int | None = None, seconds: float | None = None,
           models: str = "default", json_out: JsonFlag = False) -> None:
    """What the robot executes, by decoding mode and P(connect): the live pipeline and the MuJoCo robot beside it,
    the executed motion scored against the operator's, collisions and contacts counted on it; the mode that wins.

    Args:
        data: test clips instead of the built-in test sequences; every one is used unless --max-sequences.
        validation: clips the Kalman baseline is tuned on (never a test clip); the synthetic validation sets by
            default.
        p_connect: the connection probabilities.
        replicas: seeded Bernoulli masks (and search seeds) per sequence and P.
        seed: seed of the masks, the search and the synthetic sequences.
        out: folder for JSON and CSV.
        max_sequences: use only the first N test sequences.
        seconds: trim each sequence (reduced runs).
        models: checkpoint name or path prefix.
        json_out: print the result as JSON.
    """
    from experiments.follow import run_follow

    _check_run(replicas, max_sequences, seconds, tuple(p_connect))
    m, seqs, val = _test_and_validation(data, validation, max_sequences, seconds, seed, models)
    result = run_follow(m, seqs, val, tuple(p_connect), replicas, seed, out, progress=not json_out)
    _emit(result, json_out, ("executed_mse", "executed_lag_frames", "executed_jerk", "executed_collision_points"),
          key="P", extra=(f"winner: {result['winner']}", json.dumps(result["per_p"])))


def associator(replicas: int = 5, seed: int = 0, out: Path = Path("runs/associator"), sequences: int = 15,
               seconds: float | None = None, models: str = "default", json_out: JsonFlag = False) -> None:
    """§4.2: recall the gesture from the faces, learned online, across sessions and in sample (Fig. 12-13).

    Args:
        replicas: random-node baselines per sequence.
        seed: base seed.
        out: folder for JSON, CSV and PNG.
        sequences: how many test sequences.
        seconds: trim each sequence (reduced runs).
        models: checkpoint name or path prefix.
        json_out: print the result as JSON.
    """
    from experiments.association import run_association
    from experiments.paper import synthetic_sequences
    from shared.models.bundle import Models

    _check_run(replicas, sequences, seconds, sequences_flag="--sequences")
    m = Models.load(models)
    seqs = synthetic_sequences(m, sequences, seed)
    others = synthetic_sequences(m, sequences, seed, session=1)
    if seconds is not None:
        seqs, others = ([s.trimmed(int(seconds * 30)) for s in ss] for ss in (seqs, others))
    result = run_association(m, seqs, others, replicas, seed, out, progress=not json_out)
    pr = result["pruning"]
    _emit(result, json_out, ("mse", "mse_dtw", "lag_frames", "jerk"),
          extra=(f"nodes {pr['nodes_before']} -> {pr['nodes_after']} after pruning ({pr['fewer_pct']}% fewer; "
                 "paper 55.6%)",))


def report(collect: Path | None = None, dataset: str = "synthetic", figures: bool = False,
           results: Path = Path("experiments/results"), out: Path = Path("experiments/RESULTS.md"),
           notes: Path | None = Path("experiments/NOTES.md")) -> None:
    """Write RESULTS.md from the JSON under experiments/results/ (after copying a run's JSON there with --collect).

    Args:
        collect: a folder of experiment outputs (dropout/, collision/, ...) to copy into results/<dataset>/ first.
        dataset: the results folder for --collect (synthetic, mocap, kinect, or a new one).
        figures: with --collect, copy the run's figures too (never for licensed data).
        results: the committed results folder.
        out: the report.
        notes: the discussion, with {{placeholders}} filled from the results.
    """
    from experiments.report import collect as copy_results
    from experiments.report import write_report

    if collect is not None:
        for path in copy_results(collect, dataset, results, figures):
            print(f"collected {path}")
    print(write_report(results, out, notes))


def faults(short: bool = False, out: Path | None = None, json_out: JsonFlag = False) -> None:
    """The fault campaign against the real processes: kill -9 and restarts, heavy and bursty loss, hostile frames.

    Args:
        short: the quick version (the test suite runs it).
        out: folder for the processes' logs and summaries.
        json_out: print the table as JSON.
    """
    from experiments.faults import run_faults

    cases = run_faults(short, out)
    if json_out:
        print(json.dumps([c.as_dict() for c in cases], indent=2))
    else:
        print(f"{'case':34s} {'expected':62s} {'pass':5s} observed")
        for c in cases:
            print(f"{c.case:34s} {c.expected:62s} {'yes' if c.passed else 'NO':5s} {c.observed}")
    if not all(c.passed for c in cases):
        raise SystemExit(1)


def soak(minutes: float = 30.0, loss_rate: float = 0.3, out: Path | None = None, json_out: JsonFlag = False) -> None:
    """Demo traffic at 30 Hz for a long time: the robot's RSS growth, tick p99 and counters (a benchmark, not CI).

    Args:
        minutes: how long.
        loss_rate: netem's loss.
        out: the session folder (default runs/soak-<time>/).
        json_out: print the result as JSON.
    """
    from experiments.soak import run_soak
    from shared.errors import require_positive
    from shared.loss import make_loss

    require_positive("--minutes", minutes)
    make_loss(loss_rate)  # netem's own check of the flag
    result = run_soak(minutes, loss_rate, out)
    if json_out:
        print(json.dumps(result, indent=2))
    else:
        print(json.dumps({k: v for k, v in result.items() if k != "rss_samples"}, indent=2))


def scale(sessions: tuple[int, ...] = (1, 2, 4, 8), seconds: float = 20.0, netem: bool = False, probes: bool = False,
          out: Path | None = None, json_out: JsonFlag = False) -> None:
    """N operator-robot sessions through one Zenoh router on this machine: latency, leaks, CPU per session.

    Args:
        sessions: the numbers of sessions to run, one condition each, fewest first.
        seconds: operator frames per condition [s].
        netem: a netem relay per session (30% loss) as well.
        probes: a passive listener of every session's frames and an idle probe publisher on the router as well: the
            link's share of the latency (`listener_ms_*`, `probe_ms_*`).
        out: folder for the processes' logs and summaries.
        json_out: print the result as JSON.
    """
    from experiments.scale import run_scale
    from shared.errors import ConfigError, require_positive

    if not sessions or min(sessions) < 1:
        raise ConfigError(f"--sessions must be one or more counts of at least 1, got {list(sessions)}")
    require_positive("--seconds", seconds)
    result = run_scale(tuple(sessions), seconds, netem, out, probes)
    if json_out:
        print(json.dumps(result, indent=2))
        return
    keys = ("sessions", "transport_ms_p50", "transport_ms_p99", "p99_over_one", "transport_ms_p99_worst_session",
            "worst_p99_over_one", "operator_put_ms_p99",
            "tick_late_ms_p99", "age_at_use_ms_p99", "frames_sent", "frames_received",
            "frames_rejected", "frames_wrong_session", "robot_cpu_pct_per_session", "operator_cpu_pct_per_session",
            "router_cpu_pct", *(("listener_ms_p99", "probe_ms_p99") if probes else ()))
    cells = [list(keys), *[[str(row[k]) for k in keys] for row in result["results"]]]
    widths = [max(len(line[i]) for line in cells) for i in range(len(keys))]
    for line in cells:
        print("  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)))
    print(json.dumps(result["checks"]), f"p99 ratio {result['p99_ratio_most_over_one']} (the slowest session's "
          f"{result['worst_session_p99_ratio_most_over_one']}), sessions within 2x {result['sessions_within_2x']}")


def linkloss(loss: tuple[int, ...] = (0, 3, 10), seconds: float = 20.0, out: Path | None = None,
             json_out: JsonFlag = False) -> None:
    """The operator behind a virtual link that drops packets (root, ip, nft): what TCP does to the frames.

    Args:
        loss: the shares of packets dropped each way [%], one condition each.
        seconds: operator frames per condition [s].
        out: folder for the processes' logs and summaries (default runs/linkloss-<time>/).
        json_out: print the result as JSON.
    """
    from datetime import datetime

    from experiments.linkloss import run_linkloss
    from shared.errors import ConfigError, require_positive

    if not loss or min(loss) < 0 or max(loss) > 100:
        raise ConfigError(f"--loss must be one or more percentages 0-100, got {list(loss)}")
    require_positive("--seconds", seconds)
    result = run_linkloss(tuple(loss), seconds, out or Path("runs") / f"linkloss-{datetime.now():%Y%m%d-%H%M%S}")
    if json_out:
        print(json.dumps(result, indent=2))
        return
    for row in result["results"]:
        lat = row["latency_ms"]
        print(f"loss {row['loss_pct']:3d}%: frames {row['frames_accepted']} of {row['frames_sent']}, latency p50 "
              f"{lat['p50']:.1f} p99 {lat['p99']:.1f} max {lat['max']:.1f} ms, overwritten {row['overwritten']}, "
              f"fresh ticks {row['ticks']['fresh']}")


def _out_checked(command: Callable[..., None]) -> Callable[..., None]:
    """`command` with its `--out` (a folder, or a file such as the report's) tried before it runs: an experiment
    can take an hour, and one whose results cannot be written should fail before, not after."""
    signature = inspect.signature(command)

    @functools.wraps(command)
    def checked(*args: Any, **kwargs: Any) -> None:
        bound = signature.bind_partial(*args, **kwargs)
        bound.apply_defaults()
        out = bound.arguments.get("out")
        if out is not None:
            check_writable("--out", Path(out), folder=not Path(out).suffix)
        command(*args, **kwargs)

    return checked


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-lab`."""
    np.seterr(all="ignore")
    commands: dict[str, Any] = {"demo": demo, "dropout": dropout, "collision": collision, "follow": follow,
                                "predictability": predictability, "associator": associator,
                                "datastats": datastats, "reconstruct": reconstruct, "bench": bench,
                                "report": report, "faults": faults, "soak": soak, "scale": scale,
                                "linkloss": linkloss}
    commands = {name: _out_checked(fn) for name, fn in commands.items()}
    return cli_main("plbm-lab", lambda: tyro.extras.subcommand_cli_from_dict(commands, args=argv, prog="plbm-lab"))


if __name__ == "__main__":
    raise SystemExit(main())
