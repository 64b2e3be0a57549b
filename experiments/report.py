"""`experiments/RESULTS.md`: generated from the experiments' JSON committed under `experiments/results/`.

`collect` copies one run's JSON files (small summaries, never data) into `experiments/results/<dataset>/`;
`write_report` turns every JSON there into the report, draws the frontier figures from them, and expands the
hand-written discussion (`NOTES.md`), whose numbers are placeholders `{{dataset.file.key.key...}}` filled from the
same JSON: every number in the report comes from a committed file, and the same files give the same report.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Any

from shared.errors import ConfigError

PAPER = {
    "dropout": "PLBM signals (B, C, D) jerk 0.45-0.50; A 0.88; E mostly above 0.6 (above 0.88 for P 0.5-0.9); "
               "D more accurate than C for most P and close to B for P 0.1-0.8 (DTW-aligned)",
    "collision": "PLBM + EA jerk 0.516 against the reactive clamp's 0.917; DTW accuracy 0.726 against 0.559 for PLBM "
                 "without constraint; no collision points with the EA",
    "associator": "final weights 55.6% fewer than the initial ones; the recalled gesture similar to the truth",
}
DATASETS = {"synthetic": "the built-in synthetic test sequences (Kinect-like sensor noise; the noise-free truth known)",
            "mocap": "the Bandai test takes (held-out styles, clean optical mocap)",
            "kinect": "the two real Kinect v2 captures (noisy; each scored with the baselines tuned on the other)"}
EXPERIMENTS = ("reconstruct", "associator", "dropout", "collision", "follow")
FIGURES_OF = "synthetic"  # figures that show motion are copied from this data set only (never of licensed data)


# -- collecting ----------------------------------------------------------------------------------------------------
def collect(src: Path, dataset: str, results: Path = Path("experiments/results"), figures: bool = False
            ) -> list[Path]:
    """Copy every experiment JSON under `src` into `results/<dataset>/` (figure paths as file names; the figures
    themselves only with `figures`)."""
    if not src.is_dir():
        raise ConfigError(f"--collect {src}: no such folder")
    if not re.fullmatch(r"[a-z0-9][a-z0-9_-]*", dataset):
        raise ConfigError(f"--dataset {dataset!r}: a results folder name (lower case, digits, - and _), "
                          f"such as {sorted(p.name for p in results.iterdir() if p.is_dir())}")
    runs = [(path, json.loads(path.read_text())) for path in sorted(src.rglob("*.json"))]
    runs = [(path, r) for path, r in runs if "results" in r or "clips" in r]
    if not runs:
        raise ConfigError(f"--collect {src}: no experiment output (a JSON with results) under it")
    dest = results / dataset
    dest.mkdir(parents=True, exist_ok=True)
    written = []
    for path, r in runs:
        kept = {}
        for key, f in r.get("files", {}).items():
            fig = path.parent / Path(f).name  # figures are written beside their JSON
            if figures and f.endswith(".png") and fig.exists() and key != "frontier":  # the report draws that one
                shutil.copy(fig, dest / fig.name)
                kept[key] = fig.name
        r["files"] = kept
        target = dest / f"{path.parent.name}.json"  # the run's folder names it: dropout, dropout_wavehand, ...
        target.write_text(json.dumps(r, indent=1) + "\n")
        written.append(target)
    return written


def load_results(results: Path) -> dict[str, dict[str, Any]]:
    """{dataset: {file stem: JSON}} for every committed result."""
    out: dict[str, dict[str, Any]] = {}
    for d in sorted(p for p in results.iterdir() if p.is_dir()):
        out[d.name] = {f.stem: json.loads(f.read_text()) for f in sorted(d.glob("*.json"))}
    return out


# -- placeholders ----------------------------------------------------------------------------------------------------
_PLACEHOLDER = re.compile(r"\{\{([^}|]+)(?:\|([^}]+))?\}\}")


def lookup(data: dict[str, Any], path: str) -> Any:
    """The value at a dotted path (`bandai.dropout.results.D.0.5.mse.median`); keys may contain dots (`0.5`)."""
    node: Any = data
    parts = path.strip().split(".")
    k = 0
    while k < len(parts):
        for j in range(len(parts), k, -1):  # the longest key that exists, so "0.5" is one key
            key = ".".join(parts[k:j])
            if isinstance(node, dict) and key in node:
                node, k = node[key], j
                break
            if isinstance(node, list) and key.isdigit() and int(key) < len(node):
                node, k = node[int(key)], j
                break
        else:
            raise KeyError(f"no {'.'.join(parts[: k + 1])!r} in the results (path {path!r})")
    return node


def expand(text: str, data: dict[str, Any]) -> str:
    """Fill `{{path}}`, `{{path|fmt}}`, `{{a / b|fmt}}` (a ratio) and `{{path|len}}` from the results."""
    def fill(m: re.Match[str]) -> str:
        expr, fmt = m.group(1), m.group(2) or ".3g"
        if " / " in expr:
            a, b = (float(lookup(data, e)) for e in expr.split(" / "))
            value: Any = a / b if b else float("inf")
        else:
            value = lookup(data, expr)
        if fmt == "len":
            return str(len(value))
        return format(value, fmt) if isinstance(value, int | float) and not isinstance(value, bool) else str(value)

    return _PLACEHOLDER.sub(fill, text)


# -- tables ----------------------------------------------------------------------------------------------------------
def _cell(st: dict[str, float], fmt: str = ".3g") -> str:
    return f"{st['median']:{fmt}} [{st['q1']:{fmt}}, {st['q3']:{fmt}}]"


def dropout_table(r: dict[str, Any], metrics: tuple[str, ...] = ("mse", "mse_dtw", "lag_frames", "jerk", "mse_clean")
                  ) -> str:
    """Median [q1, q3] of each metric per signal and P(connect)."""
    res = r["results"]
    ps = list(next(iter(res.values())))
    lines = ["| signal | metric | " + " | ".join(f"P={p}" for p in ps) + " |", "|---|---|" + "---|" * len(ps)]
    for m in metrics:
        for sig, per in res.items():
            if m in per[ps[0]]:
                lines.append(f"| {sig} | {m} | " + " | ".join(_cell(per[p][m]) for p in ps) + " |")
    return "\n".join(lines)


def flat_table(res: dict[str, Any], metrics: tuple[str, ...]) -> str:
    """Median [q1, q3] per signal and metric."""
    shown = [m for m in metrics if any(m in per for per in res.values())]
    lines = ["| signal | " + " | ".join(shown) + " |", "|---|" + "---|" * len(shown)]
    for sig, per in res.items():
        lines.append(f"| {sig} | " + " | ".join(_cell(per[m]) if m in per else "-" for m in shown) + " |")
    return "\n".join(lines)


def checks(c: dict[str, bool]) -> str:
    """The checks as a list."""
    return "\n".join(f"- {'holds' if v else '**does NOT hold**'}: {k.replace('_', ' ')}" for k, v in c.items())


def verdict(r: dict[str, Any]) -> str:
    """Who wins at each P, from the medians: the most accurate (raw MSE), the smoothest, and PLBM's D against both."""
    res = r["results"]
    lines = ["| P | most accurate (raw MSE) | smoothest (jerk) | D's raw MSE / best | D's jerk / smoothest pose "
             "baseline's |", "|---|---|---|---|---|"]
    for p in next(iter(res.values())):
        signals = [s for s in res if s != "A"]
        acc = min(signals, key=lambda s: res[s][p]["mse"]["median"])
        smooth = min(signals, key=lambda s: res[s][p]["jerk"]["median"])
        pose = [s for s in signals if s not in ("B", "C", "D")]
        best_pose_jerk = min(res[s][p]["jerk"]["median"] for s in pose)
        d = res["D"][p]
        best_mse = res[acc][p]["mse"]["median"]
        lines.append(f"| {p} | {acc} ({best_mse:.3g}) | {smooth} ({res[smooth][p]['jerk']['median']:.3g}) | "
                     f"{d['mse']['median'] / best_mse:.3g} | {d['jerk']['median'] / best_pose_jerk:.3g} |")
    fr = r.get("frontier")
    if fr:
        front = [s for s, by in fr["dominated_by"].items() if not by]
        lines.append(f"\nAt P = {fr['p_connect']:g} no other signal is both more accurate and smoother than: "
                     f"{', '.join(front)} (the Pareto front of the frontier figure).")
    return "\n".join(lines)


def follow_verdict(r: dict[str, Any]) -> str:
    """Per P, the mode whose executed motion is nearer the operator's and the smoother one; the mode that wins."""
    lines = ["| P | more accurate (executed raw MSE) | smoother (executed jerk) |", "|---|---|---|"]
    lines += [f"| {p} | {v['more_accurate']} | {v['smoother']} |" for p, v in r["per_p"].items()]
    return "\n".join(lines) + f"\n\nThe mode that wins (the more accurate at most P): **{r['winner']}**."


def anchored_table(targets: dict[str, dict[str, Any]]) -> str:
    """The anchored mode's targets per P: each ratio at most 1 meets its target (`plbm-lab dropout` computes them)."""
    clean = any("mse_clean_over_nearest_other" in t for t in targets.values())
    lines = ["| P | raw MSE / best of E, extrapolate, kalman | jerk / max(0.5 kalman, 1.5 truth) | jerk / (0.5 E) | "
             "lag [frames] | more accurate and smoother |" + (" mse_clean / nearest other signal |" if clean else ""),
             "|---|---|---|---|---|---|" + ("---|" if clean else "")]
    for p, t in targets.items():
        lines.append(f"| {p} | {t['mse_over_best_pose_baseline']:.3g} | {t['jerk_over_target']:.3g} | "
                     f"{2 * t['jerk_over_E']:.3g} | {t['lag_frames']:g} | {', '.join(t['dominated_by']) or '-'} |"
                     + (f" {t.get('mse_clean_over_nearest_other', float('nan')):.3g} |" if clean else ""))
    return "\n".join(lines)


def frontier_figure(fr: dict[str, Any], path: Path, title: str) -> Path:
    """The frontier figure, drawn from the JSON."""
    from experiments.dropout import frontier_figure as draw

    return draw(fr, path, title)


def section(kind: str, name: str, r: dict[str, Any], dataset: str, figs_dir: Path | None, rel: str) -> str:
    """One experiment on one data set."""
    figs = [f"![{k}]({rel}/{dataset}/{v})" for k, v in r.get("files", {}).items() if v.endswith(".png")]
    head = f"### {name} on {dataset}\n\n"
    if kind == "reconstruct":
        m = r["mean"]
        body = (f"{len(r['clips'])} clips, means. Decoded from the styles alone (signal B), raw MSE {m['mse']:.3g} "
                f"({m['mse_over_mean_pose']:.3g} of the mean pose's), DTW-MSE {m['mse_dtw']:.3g} "
                f"({m['mse_dtw_over_mean_pose']:.3g} of the mean pose's), lag {m['lag_frames']:.3g} frames; jerk "
                f"{m['jerk_decoded']:.3g} against the truth's {m['jerk_truth']:.3g}. Encoder transition delay "
                f"{r.get('transition_delay_frames', '-')} frames"
                + (f"; the anchored command's delay {r['transition_delay_frames_anchored']} frames (every frame "
                   f"received), {r.get('transition_delay_frames_anchored_p50', '-')} (half of them)"
                   if "transition_delay_frames_anchored" in r else "") + ".\n")
        return head + body + ("\n" + " ".join(figs) + "\n" if figs else "")
    reps = f", {r['replicas']} replicas" if "replicas" in r else ""
    body = f"{len(r['sequences'])} sequences{reps}. Median [q1, q3].\n\n"
    if kind == "dropout":
        t = r.get("tuned", {})
        body += (f"Baselines tuned on {len(t.get('validation', []))} validation clips (objective {t.get('objective')}):"
                 f" Kalman {t.get('kalman')}, One-Euro {t.get('one_euro')}.\n\n{verdict(r)}\n\n{dropout_table(r)}\n")
        if "anchored_targets" in r:
            body += ("\nThe anchored mode's targets (medians; a ratio at most 1 meets its target):\n\n"
                     + anchored_table(r["anchored_targets"]) + "\n")
        if "frontier" in r:
            fig = f"frontier_{name}.png"
            if figs_dir is not None:
                frontier_figure(r["frontier"], figs_dir / dataset / fig,
                                f"{dataset} ({name}): raw MSE against jerk at P = {r['frontier']['p_connect']:g}")
            figs.insert(0, f"![frontier]({rel}/{dataset}/{fig})")
    elif kind == "follow":
        t = r.get("tuned", {})
        body += (f"The executed motion (the live pipeline, the MuJoCo robot beside it); the Kalman baseline tuned on "
                 f"{len(t.get('validation', []))} validation clips: {t.get('kalman')}."
                 f"\n\n{follow_verdict(r)}\n\n"
                 + dropout_table(r, ("executed_mse", "executed_mse_clean", "executed_lag_frames", "executed_jerk",
                                     "truth_jerk", "command_mse", "command_jerk", "guard_ticks",
                                     "executed_collision_points", "contacts_self", "contacts_table")) + "\n")
    elif kind == "collision":
        body += flat_table(r["results"], ("jerk", "mse", "mse_dtw", "lag_frames", "crossings_pre_clamp",
                                          "crossing_ticks", "clamp_ticks", "guard_ticks", "executed_mse",
                                          "executed_jerk", "executed_collision_points", "contacts_table",
                                          "contacts_audience", "contacts_self"))
        s = r["search"]
        body += (f"\n\nSearch per replan: {s['replans']} replans, p50 {s['search_ms_p50']} ms, p99 {s['search_ms_p99']}"
                 f" ms, max {s['search_ms_max']} ms, {s.get('over_budget', '-')} over the {s.get('budget_ms')} ms "
                 f"budget; ticks of PLBM + EA with a crossing before the clamp: "
                 f"{100 * s.get('plbm_ea_crossing_tick_frac', 0):.2f}%.\n")
    else:
        body += flat_table(r["results"], ("mse", "mse_dtw", "lag_frames", "mse_dtw_vs_B", "jerk"))
        p = r["pruning"]
        body += (f"\n\nNodes: {p['nodes_before']} learned, {p['nodes_after']} after pruning: {p['fewer_pct']}% fewer "
                 f"(paper: 55.6%).\n")
    if kind in PAPER:
        body += f"\nPaper: {PAPER[kind]}.\n"
    body += "\n" + checks(r.get("checks", {})) + "\n"
    return head + body + ("\n" + " ".join(figs) + "\n" if figs else "")


def render(results: Path = Path("experiments/results"), notes: Path | None = Path("experiments/NOTES.md"),
           rel: str = "results", figures: bool = True) -> str:
    """The report's text from every JSON under `results` (figure links relative to the report: `rel`); with
    `figures`, the frontier figures are drawn beside the JSON."""
    data = load_results(results)
    text = expand(notes.read_text(), data) if notes is not None and notes.exists() else ""
    parts = ["# Results: the paper's experiments (§4) and the baselines teleoperation uses\n",
             "Generated by `plbm-lab report` from the JSON files under `experiments/results/` (every number below "
             "is read from them; the same files give the same report). Medians with quartiles over sequences x "
             "replicas. Raw MSE is the primary accuracy: DTW alignment hides delay, and `lag_frames` shows it.\n",
             text]
    for dataset, files in data.items():
        parts.append(f"\n## {dataset}: {DATASETS.get(dataset, dataset)}\n")
        for kind in EXPERIMENTS:
            for name, r in files.items():
                if name.split("_")[0] == kind:
                    parts.append(section(kind, name, r, dataset, results if figures else None, rel))
    return "\n".join(parts)


def write_report(results: Path = Path("experiments/results"), out: Path = Path("experiments/RESULTS.md"),
                 notes: Path | None = Path("experiments/NOTES.md")) -> Path:
    """Write RESULTS.md (see `render`)."""
    rel = str(results.relative_to(out.parent)) if results.is_relative_to(out.parent) else str(results.resolve())
    out.write_text(render(results, notes, rel))
    return out
