"""`plbm-operator`: encode the operator's skeleton and face into styles and publish one StyleFrame per frame."""

from __future__ import annotations

import os
import secrets
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import tyro

from operator_client.camera import TrackerConfig
from operator_client.loop import Decoupling, operator_loop
from operator_client.robot_watch import RobotWatch
from operator_client.sources import FACE_SOURCES, SKELETON_SOURCES, make_source
from operator_client.view import OperatorView, OperatorViewConfig
from shared.data.playback import Playback, ScenarioKind
from shared.errors import ConfigError, require_positive
from shared.models.bundle import Models
from shared.process import StopFlag, check_writable, entry_point, say, write_json
from shared.scheduling import compute_slice
from shared.wire import (
    encode_clock,
    key_operator_clock,
    key_operator_control,
    key_operator_style,
    key_robot_state,
    key_tracker_skeleton,
)
from shared.zenoh_config import (
    EPHEMERAL_LOOPBACK,
    ROBOT_ENDPOINT,
    ZenohArgs,
    build_config,
    open_session,
    watch_connections,
)

Flat = tyro.conf.arg(name="", prefix_name=False)


@dataclass
class OperatorConfig:
    """The operator client."""

    session: str = "default"  # Zenoh session name in the key expressions
    skeleton: str = "synthetic"  # camera[:INDEX] | video:PATH | synthetic | file:PATH (BVH, CSV, npz) | zenoh[:KEY]
    face: str = "auto"  # auto (as a camera/video skeleton) | camera[:INDEX] | video:PATH | synthetic | file:PATH | none
    loop: bool = False  # a video source starts again at its end (otherwise the client exits when it ends)
    preview: Path | None = None  # write the tracked images, with the skeleton and face drawn over them, to this .mp4
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    # the live page's flags without a prefix: --view web, --view-host, --view-port, --view-image-hz
    view: Annotated[OperatorViewConfig, Flat] = field(default_factory=OperatorViewConfig)
    scenario: ScenarioKind = "demo"  # the synthetic scenario (the robot's synthetic audience plays the same)
    scenario_sequences: int = 2  # scenes of the scenario played back to back, looped
    seed: int = 0  # scenario seed (give the robot the same)
    fps: float = 30.0  # capture and publish rate [Hz]
    duration_s: float | None = None  # stop after this long; None runs until SIGINT/SIGTERM
    decouple: str = ""  # decoupling schedule in seconds from start, e.g. "10-15,30-40"
    keyboard: bool = True  # in a terminal, 'd' toggles decoupling and 'q' quits
    publish_pose: bool = True  # also send the newest pose (for pose-based baselines and evaluation)
    # a stale face is no face: the robot learns nothing from frames without one
    face_hold_s: float = 0.5  # a face unseen this long [s] goes out no more until it is seen again
    models: str = "default"  # gesture checkpoint name or path prefix
    face_models: str = "default"  # face encoder checkpoint name or path
    status_every_s: float = 5.0  # one status line this often
    summary: Path | None = None  # write the exit summary here as JSON
    json: bool = False  # print the exit summary as JSON (otherwise a few lines for a person)
    zenoh: ZenohArgs = field(default_factory=ZenohArgs)

    def __post_init__(self) -> None:
        require_positive("--fps", self.fps)
        require_positive("--duration-s", self.duration_s, "run until stopped")
        require_positive("--status-every-s", self.status_every_s)
        require_positive("--face-hold-s", self.face_hold_s)


def parse_schedule(text: str) -> list[tuple[float, float]]:
    """`"10-15,30-40"` -> [(10, 15), (30, 40)] seconds."""
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            a, b = (float(x) for x in part.split("-"))
        except ValueError as exc:
            raise ConfigError(f"--decouple {text!r}: each part reads START-END in seconds, e.g. 10-15") from exc
        if not 0 <= a < b:
            raise ConfigError(f"--decouple {part!r}: need 0 <= start < end")
        out.append((a, b))
    return out


def face_spec(cfg: OperatorConfig) -> str:
    """The face source: `auto` follows a camera or video skeleton, and is the synthetic face otherwise."""
    if cfg.face != "auto":
        return cfg.face
    kind = cfg.skeleton.partition(":")[0]
    return cfg.skeleton if kind in ("camera", "video") else "synthetic"


def _keyboard(decoupling: Decoupling, stop: StopFlag, log: Any) -> None:
    """'d' toggles decoupling, 'q' quits (cbreak mode, restored on exit)."""
    import termios
    import tty

    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while not stop:
            import select

            ready, _, _ = select.select([sys.stdin], [], [], 0.2)
            if not ready:
                continue
            key = sys.stdin.read(1)
            if key == "d":
                decoupling.toggle()
                log(f"operator: decoupling toggled ({'on' if decoupling.toggled else 'off'})")
            elif key == "q":
                stop.set()
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def run(cfg: OperatorConfig, stop: StopFlag | None = None, log: Any = say) -> dict[str, Any]:
    """Build, connect, loop, and always disconnect; returns the exit summary."""
    import zenoh

    stop = stop if stop is not None else StopFlag()
    check_writable("--summary", cfg.summary)
    check_writable("--preview", cfg.preview)
    models = Models.load(cfg.models, cfg.face_models)
    decoupling = Decoupling(parse_schedule(cfg.decouple))
    run_id = secrets.randbits(64)
    conf = build_config(cfg.zenoh, default_listen=[EPHEMERAL_LOOPBACK], default_connect=[ROBOT_ENDPOINT])
    t_start = time.monotonic()
    with open_session(conf) as session:
        links = watch_connections(session, "operator", log)

        def on_clock(query: Any) -> None:  # the robot asks for this process's time now and then (shared/clock.py)
            query.reply(query.key_expr, encode_clock(run_id, time.time_ns()))

        clock = session.declare_queryable(key_operator_clock(cfg.session), on_clock)
        playback = None
        if "synthetic" in (cfg.skeleton.split(":")[0], face_spec(cfg).split(":")[0]):
            playback = Playback.build(cfg.scenario, cfg.seed, cfg.scenario_sequences, cfg.fps)
        view = (OperatorView(cfg.view, cfg.summary.parent if cfg.summary else Path("runs"))
                if cfg.view.view == "web" else None)
        if view is not None:
            log(f"operator: live view at {view.url}" + ("" if cfg.skeleton.partition(":")[0] in ("camera", "video")
                                                        else " (it shows a camera or video source; this is none)"))
        ctx = {"playback": playback, "fps": cfg.fps, "session": session,
               "tracker_key": key_tracker_skeleton(cfg.session), "tracker": cfg.tracker, "loop": cfg.loop,
               "preview": cfg.preview, "view": view}
        skeleton = make_source(cfg.skeleton, SKELETON_SOURCES, ctx)
        try:
            face = make_source(face_spec(cfg), FACE_SOURCES, ctx)
        except BaseException:
            skeleton.close()
            raise
        key = key_operator_style(cfg.session)
        publisher = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP,
                                              priority=zenoh.Priority.REAL_TIME, express=True)

        def on_matching(status: Any) -> None:  # Zenoh tells a publisher when subscribers to its key come and go
            log(f"operator: a robot is subscribed to {key}" if status.matching
                else f"operator: no robot is subscribed to {key} any more: frames go nowhere until one is back")

        matching = publisher.declare_matching_listener(on_matching)
        status: Any = publisher.matching_status  # a MatchingStatus (the type stubs say bool)
        if not getattr(status, "matching", status):
            log(f"operator: no robot is subscribed to {key} yet (is plbm-robot running, with the same --session and "
                "a Zenoh endpoint this process reaches?); publishing anyway")

        def on_control(sample: Any) -> None:
            word = sample.payload.to_bytes().decode(errors="replace").strip()
            if word in ("decouple", "couple", "toggle"):
                decoupling.toggle({"decouple": True, "couple": False, "toggle": None}[word])
                log(f"operator: control {word!r}")

        control = session.declare_subscriber(key_operator_control(cfg.session), on_control)
        watch = RobotWatch(run_id)
        robot_state = session.declare_subscriber(key_robot_state(cfg.session), watch.on_sample)
        if cfg.keyboard and sys.stdin.isatty() and os.name == "posix":
            threading.Thread(target=_keyboard, args=(decoupling, stop, log), daemon=True).start()
            log("operator: press 'd' to toggle decoupling, 'q' to quit")
        pace = (f"at {cfg.fps:g} Hz" if not skeleton.paced else f"as the {skeleton.sensor}'s frames come"
                + ("" if skeleton.rate_hz is None else f" ({skeleton.rate_hz:g} fps)"))
        log(f"operator: run {run_id:016x} publishing on {key} {pace}")
        try:
            with compute_slice():  # the encoding yields the cores to the threads a frame wakes (shared/scheduling.py)
                stats = operator_loop(cfg, skeleton, face, models, publisher.put, decoupling, stop, run_id, log,
                                      watch, view)
        finally:
            matching.undeclare()
            clock.undeclare()
            links.undeclare()
            control.undeclare()
            robot_state.undeclare()
            publisher.undeclare()
            skeleton.close()
            face.close()
            if view is not None:
                view.close()
    summary = stats.summary(run_id, time.monotonic() - t_start)
    summary["toggles"] = decoupling.toggles
    summary["robot"] = watch.summary()
    summary.update(skeleton.stats())
    write_json(cfg.summary, summary)
    return summary


def human_summary(s: dict[str, Any]) -> str:
    """The exit summary for a person."""
    lines = [f"operator: sent {s['frames_sent']} frames in {s.get('publishing_s', s['seconds']):.1f} s "
             f"({s['rate_hz']:.1f} Hz; {s['seconds']:.1f} s with the start-up), "
             f"{s['frames_decoupled']} decoupled; encoding p50 {s['encode_us_p50'] / 1e3:.2f} ms"
             + (f"; {s['ended']}" if s.get("ended") else "")]
    t = s.get("tracker")
    if t:
        lines.append(f"operator: {t['source']} ({t['model']}): tracked {100 * t['tracked_frac']:.0f}% of "
                     f"{t['frames']} images, face in {100 * t['face_frac']:.0f}%, arms out of view (at rest) "
                     f"{100 * t.get('arms_resting_frac', 0.0):.0f}% of the time, {t['images_dropped']} dropped while "
                     f"busy; tracking p50 {t['track_ms']['p50']:.1f} ms, p99 {t['track_ms']['p99']:.1f} ms")
    x = s.get("external_tracker")
    if x:
        rejected = sum(x["rejected"].values())
        lines.append(f"operator: the tracker on {x['key']}: {x['frames']} frames, {x['untracked']} without both "
                     f"shoulders, arms out of view (at rest) {100 * x['arms_resting_frac']:.0f}% of the time, "
                     f"{rejected} rejected" + (f" (the last: {x['last_error']})" if rejected else "")
                     + (f"; a frame waited p50 {x['waited_ms']['p50']:.2f} ms here before it went out"
                        if x["frames"] else ""))
    r = s.get("robot")
    if r is not None:
        lines.append(f"operator: the robot took {100 * r['frames_taken_frac']:.1f}% of this run's frames"
                     if "frames_taken_frac" in r else "operator: no word from a robot in this session"
                     if r["states"] == 0 else "operator: the robot was heard, but never took this run's frames")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-operator`: run, then print the exit summary (JSON with --json)."""
    return entry_point("plbm-operator", OperatorConfig, run, __doc__, argv, human_summary)


if __name__ == "__main__":
    raise SystemExit(main())
