"""The camera tracker's speed: MediaPipe on the frames of a real video at 640x360 (our Pose + Face Mesh pair beside
Holistic and Pose alone, in the same run), then capture -> robot command through the two real processes."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.launch import free_port, launched

CLIP = Path(__file__).resolve().parents[1] / "tests" / "data" / "video" / "singer_seated_640x360.mp4"


def _pct(x: list[float], q: float) -> float:
    return round(float(np.percentile(x, q)), 2)


def tracker_ms(model: str, images: list[np.ndarray], passes: int = 2) -> list[float]:
    """Wall time of one image through a tracker backend [ms], every image of the clip `passes` times in order."""
    import cv2

    from shared.tracking.holistic import TrackerModel, open_backend

    if model == "pose_only":
        from shared.tracking.holistic import _mediapipe, quiet_stderr

        with quiet_stderr():
            graph = _mediapipe().solutions.pose.Pose(model_complexity=1)

        def run(rgb: np.ndarray) -> object:
            return graph.process(rgb)

        close = graph.close
    else:
        backend = open_backend(TrackerModel(model=model))  # type: ignore[arg-type]
        run, close = backend.process, backend.close
    rgbs = [cv2.cvtColor(im, cv2.COLOR_BGR2RGB) for im in images]
    out: list[float] = []
    try:
        for _ in range(passes):
            for rgb in rgbs:
                t0 = time.perf_counter()
                run(rgb)
                out.append((time.perf_counter() - t0) * 1e3)
    finally:
        close()
    return out[5:]  # the first images find the person (detection), then the models track


def bench_tracker(seconds: float = 30.0, clip: Path = CLIP) -> dict[str, float]:
    """`tracker_ms_p99` (target <= 40) and `capture_to_command_ms_p99` (target <= 80), with their stages."""
    from shared.tracking.video import read_video

    images, fps = read_video(clip, width=640)
    figures: dict[str, float] = {}
    for model, key in (("pose_face", "tracker"), ("holistic", "tracker_holistic"), ("pose_only", "tracker_pose_only")):
        ms = tracker_ms(model, images)
        figures[f"{key}_ms_p50"], figures[f"{key}_ms_p99"] = _pct(ms, 50), _pct(ms, 99)
    # capture -> command live: the robot at its default 30 Hz, which a 25 fps clip cannot phase-lock to (a frame
    # waits up to a whole period for its tick), and at the camera's rate, where its tick locks to the frames
    for tick_hz, suffix in ((30.0, ""), (fps, "_matched")):
        s, o = _live(clip, seconds, tick_hz)
        stages = s["stages_ms"]
        for name in ("queue", "tracking", "encoding", "transport", "handover", "capture_to_command"):
            for q in ("p50", "p99"):
                figures[f"{name}_ms_{q}_live{suffix}"] = stages[name][q]
        figures[f"capture_to_command_ms_p50{suffix}"] = stages["capture_to_command"]["p50"]
        figures[f"capture_to_command_ms_p99{suffix}"] = stages["capture_to_command"]["p99"]
        figures[f"robot_tick_hz{suffix}"] = tick_hz
        figures[f"phase_locked_frac{suffix}"] = s["phase_locked_frac"]
        if not suffix:
            figures["tracker_images_dropped_frac_live"] = round(
                o["tracker"]["images_dropped"] / max(o["tracker"]["images"], 1), 4)
            figures["tracker_tracked_frac_live"] = o["tracker"]["tracked_frac"]
    return figures


def _live(clip: Path, seconds: float, tick_hz: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """The robot's and the operator's summaries of `seconds` of `clip` in a loop through the two real processes."""
    out = Path(tempfile.mkdtemp(prefix="plbm-tracker-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with launched(out) as launcher:
        robot = launcher.start_robot(endpoint, "--tick-hz", str(tick_hz))
        time.sleep(0.5)
        op = launcher.start("operator", "operator_client.main", "--zenoh.connect", endpoint, "--no-keyboard",
                            "--skeleton", f"video:{clip}", "--loop", "--duration-s", str(seconds),
                            "--summary", str(out / "operator.json"))
        op.popen.wait(seconds + 120)
        robot.stop(60)
    return json.loads((out / "summary.json").read_text()), json.loads((out / "operator.json").read_text())
