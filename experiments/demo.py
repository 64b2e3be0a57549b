"""The local demo: robot server, netem and operator client as three processes on loopback, then a summary."""

from __future__ import annotations

import json
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from experiments.launch import free_port, launched
from shared.errors import PlbmError, require_positive
from shared.loss import make_loss
from shared.wire import key_operator_style


def _why(text: str) -> list[str]:
    """What a failed process said about its failure: its error lines, or else the last three of its log."""
    lines = text.strip().splitlines()
    return [line for line in lines if ": error:" in line] or lines[-3:]


def run_demo(duration_s: float = 20.0, loss_rate: float = 0.3, out: Path | None = None, seed: int = 0,
             video: bool = True, decouple: str = "", robot_args: tuple[str, ...] = (),
             skeleton: str = "synthetic", face: str = "auto", view: str = "off", view_port: int = 9090,
             mirrored: bool = False, log: Any = print) -> dict[str, Any]:
    """Launch the three processes, run `duration_s` of operator frames, stop them cleanly, return the summary.

    A camera or video operator (`skeleton`) is tracked by MediaPipe in the operator process; a video loops for the
    session, and the tracked images go to `<out>/preview.mp4`; `mirrored` says its images are a mirror's.

    The robot's summary JSON gains the operator's and netem's exit summaries and the exit codes.
    """
    require_positive("--duration-s", duration_s)
    make_loss(loss_rate, None, seed)  # netem's own check of the flag, before anything is launched
    out = out or Path("runs") / f"demo-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    out = out.resolve()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    summary_path = out / "summary.json"
    with launched(out) as launcher:
        robot = launcher.start(
            "robot", "robot_server.main", "--via-netem", "--zenoh.listen", endpoint, "--out", str(out),
            "--associator", str(out / "associator.npz"), "--summary", str(summary_path), "--seed", str(seed),
            *(("--video", str(out / "robot.mp4")) if video else ()),
            *(("--view", view, "--view-port", str(view_port)) if view != "off" else ()), *robot_args)
        robot.wait_for("robot: listening", 60.0)
        if view != "off":
            url = next(line.split("live view at ", 1)[1] for line in robot.text().splitlines()
                       if "live view at" in line)
            log(f"demo: watch the robot live at {url}")
        netem = launcher.start("netem", "netem.main", "--loss-rate", str(loss_rate), "--seed", str(seed),
                               "--zenoh.connect", endpoint, "--summary", str(out / "netem.json"))
        netem.wait_for(f"netem: {key_operator_style('default')} ->", 30.0)  # its line once it forwards
        time.sleep(0.5)  # let the routes form: frames put before a subscriber's route exists are lost
        tracked = skeleton.partition(":")[0] in ("camera", "video")
        operator = launcher.start("operator", "operator_client.main", "--duration-s", str(duration_s), "--seed",
                                  str(seed), "--zenoh.connect", endpoint, "--summary", str(out / "operator.json"),
                                  "--no-keyboard", *(("--decouple", decouple) if decouple else ()),
                                  "--skeleton", skeleton, "--face", face,
                                  *(("--loop", "--preview", str(out / "preview.mp4")) if tracked else ()),
                                  *(("--tracker.mirrored",) if mirrored else ()))
        log(f"demo: robot, netem (loss {loss_rate:g}) and operator running on {endpoint}; {duration_s:g} s ...")
        operator.popen.wait(duration_s + 60.0)
        time.sleep(0.5)
        # the robot renders its video after the session (about 20 frames a second here, slower beside a browser)
        codes = {"operator": operator.popen.returncode, "netem": netem.stop(),
                 "robot": robot.stop(timeout_s=120.0 + (4.0 * duration_s if video else 0.0))}
        failed = {name: _why(proc.text()) for name, proc in
                  (("operator", operator), ("netem", netem), ("robot", robot)) if codes[name] != 0}
    if not summary_path.exists():
        raise PlbmError(f"the robot wrote no summary; its log:\n{robot.text()}")
    summary = json.loads(summary_path.read_text())
    for name in ("operator", "netem"):
        p = out / f"{name}.json"
        summary[name] = json.loads(p.read_text()) if p.exists() else None
    summary["exit_codes"] = codes
    summary["loss_rate"] = loss_rate
    summary["skeleton"] = skeleton
    if tracked and (out / "preview.mp4").exists():
        summary.setdefault("artifacts", {})["preview"] = str(out / "preview.mp4")
    summary_path.write_text(json.dumps(summary, indent=2))
    if failed:  # a session in which a process failed is no demo: say which and why
        why = "; ".join(f"{name} exited with {codes[name]}: {' / '.join(lines)}" for name, lines in failed.items())
        raise PlbmError(f"{why} (the session's summary: {summary_path})")
    return summary


def print_summary(s: dict[str, Any]) -> None:
    """The human-readable summary."""
    t = s["ticks"]
    total = max(sum(t.values()), 1)
    print(f"\nPLBM demo: {s['seconds']:.1f} s, netem loss {s['loss_rate']:g}")
    why = f" {s['rejected']}" if s["rejected"] else ""  # the reasons, when there are any
    print(f"  frames: received {s['received']}, accepted {s['accepted']}, rejected {sum(s['rejected'].values())}{why}")
    from robot_server.status import ticks_line  # the robot's own wording

    print("  ticks:  " + ticks_line(s))
    print(f"  safety: crossings before the clamp {s['crossings_pre_clamp']} ({s['crossing_ticks']} ticks), clamp ticks "
          f"{s['clamp_ticks']}, replans {s['replans']}; executed collision points {s['executed_collision_points']}, "
          f"contacts table {s['contacts_table']} audience {s['contacts_audience']} self {s['contacts_self']}; "
          f"last-line cuts on {s.get('guard_ticks', 0)} of {total} ticks "
          f"({100 * s.get('guard_ticks', 0) / total:.0f}%)")
    print(f"  motion: {s['decoder_mode']} decoding, jerk index of the command {s['jerk']:.3f}, of the executed motion "
          f"{s['executed_jerk']:.4f}")
    print(f"  timing: latency p50 {s['latency_ms']['p50']:.2f} ms p99 {s['latency_ms']['p99']:.2f} ms; tick p50 "
          f"{s['tick_ms']['p50']:.2f} ms p99 {s['tick_ms']['p99']:.2f} ms")
    stages = s.get("stages_ms", {})
    order = ("queue", "tracking", "encoding", "publish", "transport", "handover", "capture_to_command")
    if "tracking" in stages:
        print("  stages: " + ", ".join(f"{k} {stages[k]['p50']:.1f}/{stages[k]['p99']:.1f}" for k in order
                                       if k in stages) + " ms (p50/p99)")
    tracker = (s.get("operator") or {}).get("tracker")
    if tracker:
        print(f"  tracker: {tracker['source']} ({tracker['model']}), tracked {100 * tracker['tracked_frac']:.0f}% "
              f"of {tracker['frames']} images ({tracker['images_dropped']} dropped while busy), arms out of view "
              f"(at rest) {100 * tracker.get('arms_resting_frac', 0.0):.0f}% of the time, tracking p50 "
              f"{tracker['track_ms']['p50']:.1f} ms a frame")
    head = s.get("head")
    if head and head["frames_with_head"]:
        print(f"  head:   {head['frames_with_head']} frames carried it; the neck turned yaw "
              f"{head['yaw_rad'][0]:+.2f}..{head['yaw_rad'][1]:+.2f} rad, pitch {head['pitch_rad'][0]:+.2f}.."
              f"{head['pitch_rad'][1]:+.2f} rad")
    a = s["associator"]
    skipped = [f"{a[k]} {why}" for k, why in (("not_learned_arms_unseen", "with an arm out of view"),
                                               ("not_learned_no_face", "without a face")) if a.get(k)]
    print(f"  associator: {a['nodes']} nodes ({a['nodes_after_pruning']} after pruning), learned from "
          f"{a.get('learned_frames', 0)} frames" + (f", not from {' or '.join(skipped)}" if skipped else "")
          + (f"; recalled the gesture of {a['recalled_arms_away']} frames with both arms out of view"
             if a.get("recalled_arms_away") else ""))
    print(f"  exit codes: {s['exit_codes']}")
    for k, v in s["artifacts"].items():
        print(f"  {k:8s} {v}")
