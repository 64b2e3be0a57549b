"""`plbm-robot`: receive StyleFrames, run the robot's pipeline at a fixed rate, drive the simulated robot, record the
session. This module is the config and the entry point; the parts live in receiver, pipeline, loop and recording."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any

import tyro

from robot_server.audience import AUDIENCE_SOURCES, check_audience, make_audience
from robot_server.loop import LoopTiming, TickLog, robot_loop, summarize
from robot_server.pipeline import Pipeline, PipelineConfig
from robot_server.receiver import ClockProbe, Receiver
from robot_server.recording import ViewConfig, make_recorder, render_video
from robot_server.sim import SimRobot
from robot_server.status import ticks_line
from shared.associator import Associator, AssociatorConfig
from shared.boundary import DEFAULT_BOUNDARY
from shared.clock import QUERY_TIMEOUT_S
from shared.data.playback import ScenarioKind
from shared.errors import ConfigError, require_positive
from shared.loss import make_loss
from shared.models.bundle import Models
from shared.models.checkpoint import CheckpointError
from shared.process import StopFlag, check_writable, entry_point, say, write_json
from shared.scheduling import compute_slice
from shared.wire import encode_state, key_netem_style, key_operator_clock, key_operator_style, key_robot_state
from shared.zenoh_config import ROBOT_ENDPOINT, ZenohArgs, build_config, open_session, watch_connections

Flat = tyro.conf.arg(name="", prefix_name=False)


@dataclass
class RobotConfig:
    """The robot server."""

    session: str = "default"  # Zenoh session name in the key expressions
    via_netem: bool = False  # subscribe to netem's republished frames instead of the operator's
    # the pipeline's flags without a prefix: --tick-hz, --seed, --max-joint-speed-rad-s, --brain.*, --search.*
    pipeline: Annotated[PipelineConfig, Flat] = field(default_factory=PipelineConfig)
    duration_s: float | None = None  # stop after this long; None runs until SIGINT/SIGTERM
    loss_rate: float = 0.0  # in-process Bernoulli loss on the receive path (a shim for experiments)
    burst_len: float | None = None  # with --loss-rate: Gilbert-Elliott bursts of this mean length [frames]
    loss_seed: int = 0  # seed of the in-process loss decisions
    audience: str = "synthetic"  # the audience the robot sees: synthetic, file:PATH, camera[:INDEX], video:PATH or none
    # file: an OpenFace CSV; camera / video: MediaPipe's Face Mesh, the largest face in view (video looped); none: the
    # associator recalls from the operator's face alone
    scenario: ScenarioKind = "demo"  # the synthetic audience's scenario (as the operator's; seed: --seed)
    scenario_sequences: int = 2  # scenes of the audience's scenario played back to back, looped (as the operator's)
    models: str = "default"  # gesture checkpoint name or path prefix
    face_models: str = "default"  # face encoder checkpoint name or path prefix
    associator: Path | None = Path("runs/associator.npz")  # learned associations, restored at start and saved
    associator_save_every_s: float = 10.0  # save the learned associations this often, and at exit
    out: Path | None = None  # session folder; default runs/<time>/
    rerun: str = "file"  # file | spawn | connect ADDR | off
    # the live page's flags without a prefix: --view web, --view-host, --view-port, --view-camera-every-s
    view: Annotated[ViewConfig, Flat] = field(default_factory=ViewConfig)
    video: Path | None = None  # render the robot offscreen into this .mp4 after the session
    summary: Path | None = None  # write the exit summary here (default <out>/summary.json)
    state_hz: float = 5.0  # robot/state publish rate
    status_every_s: float = 5.0  # one status line in the log this often [s]
    log_seqs: bool = False  # list every accepted frame's (run, seq) and transport [ms] in the summary
    # the ids to compare with offline loss masks, the transport times to pool the latencies of several sessions
    json: bool = False  # print the exit summary as JSON (otherwise a few lines; the summary file is JSON either way)
    zenoh: ZenohArgs = field(default_factory=ZenohArgs)

    def __post_init__(self) -> None:
        require_positive("--state-hz", self.state_hz)
        require_positive("--status-every-s", self.status_every_s)
        require_positive("--associator-save-every-s", self.associator_save_every_s)
        require_positive("--duration-s", self.duration_s, "run until stopped")


def load_associator(path: Path | None, sizes: tuple[int, int, int], log: Any) -> Associator:
    """The saved associator, or a new one when there is none. The robot saves to `path` as it learns, so nothing there
    is ever overwritten unread: a file that is no associator is refused (a wrong path), and one learned with other
    style sizes (other models) is kept beside it under a name that says its sizes."""
    cfg = AssociatorConfig(sizes=sizes)
    if path is not None and path.exists():
        try:
            a = Associator.load(path)
        except CheckpointError as exc:
            raise ConfigError(f"--associator: {exc}. The robot saves what it learns there, so it does not "
                              "overwrite a file it cannot read: give another path, or move the file away") from exc
        if tuple(a.cfg.sizes) == sizes:
            log(f"robot: restored associator from {path} ({a.n} nodes)")
            return a
        kept = path.with_name(f"{path.stem}.sizes-{'-'.join(str(n) for n in a.cfg.sizes)}{path.suffix}")
        if kept.exists():  # an older one with these sizes is kept too
            kept = kept.with_name(f"{kept.stem}-{time.strftime('%Y%m%d-%H%M%S')}{path.suffix}")
        path.replace(kept)
        log(f"robot: {path} was learned with other style sizes {tuple(a.cfg.sizes)}; kept as {kept}, starting afresh")
    return Associator(cfg)


def run(cfg: RobotConfig, stop: StopFlag | None = None, log: Any = say) -> dict[str, Any]:
    """Build, connect, tick, and always disconnect and save; returns the exit summary."""
    import zenoh

    stop = stop if stop is not None else StopFlag()
    out_dir = cfg.out or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
    for flag, target in (("--summary", cfg.summary), ("--associator", cfg.associator), ("--video", cfg.video)):
        check_writable(flag, target)
    check_writable("--out", out_dir, folder=True)
    conf = build_config(cfg.zenoh, default_listen=[ROBOT_ENDPOINT], default_connect=[])  # a bad config file: now
    check_audience(cfg.audience, AUDIENCE_SOURCES)  # a typo in its path: now, not after the models load
    models = Models.load(cfg.models, cfg.face_models)
    sizes = (models.face_encoder.style_size, models.face_encoder.style_size, models.gesture_encoder.style_size)
    associator = load_associator(cfg.associator, sizes, log)
    tick_hz = cfg.pipeline.tick_hz
    robot = SimRobot(tick_hz=tick_hz)
    log("robot: building the pipeline (the first run on a machine also compiles its numeric kernels, 20-30 s)")
    pipeline = Pipeline(models, associator, cfg.pipeline, DEFAULT_BOUNDARY, robot.limits(), robot.qpos)
    fitted, asked = pipeline.search_cfg, cfg.pipeline.search
    if fitted != asked:
        log(f"robot: a replan has {fitted.budget_ms:.1f} ms (hard limit {fitted.limit_ms:.1f}) at {tick_hz:g} Hz, "
            f"to end before the next tick (--search.budget-ms {asked.budget_ms:g} and --search.limit-ms "
            f"{asked.limit_ms:g} are for a longer period)")
    audience = make_audience(cfg.audience, AUDIENCE_SOURCES, {"scenario": cfg.scenario, "seed": cfg.pipeline.seed,
                                                               "sequences": cfg.scenario_sequences, "fps": tick_hz})
    loss = make_loss(cfg.loss_rate, cfg.burst_len, cfg.loss_seed)
    receiver = Receiver(cfg.session, {"z_g": models.gesture_encoder.style_size,
                                      "z_f": models.face_encoder.style_size}, loss, cfg.log_seqs)
    rrd = out_dir / "session.rrd"
    recorder = make_recorder(cfg.rerun, rrd, DEFAULT_BOUNDARY, cfg.view, robot)
    if recorder.url:
        log(f"robot: live view at {recorder.url}")
    key = key_netem_style(cfg.session) if cfg.via_netem else key_operator_style(cfg.session)
    timing = LoopTiming(cfg.duration_s, cfg.state_hz, cfg.status_every_s, cfg.associator_save_every_s)
    path = cfg.associator

    def save() -> None:
        if path is not None:
            associator.save(path)

    def finish(ticks: TickLog) -> dict[str, Any]:
        """The session's end while Zenoh is still open: the associator saved and the summary written first, so a
        teardown that hangs (Zenoh's, once in a test run) loses nothing already learned or recorded."""
        recorder.close()
        save()
        seconds = time.monotonic() - t_start
        log(f"robot: stopped after {seconds:.1f} s")
        summary = {
            **summarize(receiver, pipeline, robot, ticks, seconds),
            **({"accepted_seqs": [[f"{r:016x}", q] for r, q in receiver.accepted_ids],
                "transport_ms_each": [round(float(ms), 3) for ms in receiver.stage_ms["transport"].values()]}
               if cfg.log_seqs else {}),
            "artifacts": {"rrd": str(rrd) if cfg.rerun == "file" else None, "video": None,
                          "summary": str(summary_path)},
            **({"audience": audience.stats()} if audience.stats() else {}),
        }
        write_json(summary_path, summary)  # before the video: a session stopped while it renders keeps its summary
        return summary

    summary_path = cfg.summary or out_dir / "summary.json"
    t_start = time.monotonic()
    finished = False
    try:
        with open_session(conf) as session:
            links = watch_connections(session, "robot", log)
            sub = session.declare_subscriber(key, receiver.on_sample)
            state_pub = session.declare_publisher(key_robot_state(cfg.session),
                                                  congestion_control=zenoh.CongestionControl.DROP)
            querier = session.declare_querier(key_operator_clock(cfg.session), timeout=QUERY_TIMEOUT_S)
            clock = ClockProbe(receiver, querier.get).start()  # before the loop: not on the computing slice
            log(f"robot: {models.provenance()}")
            log(f"robot: listening on {key} (session {cfg.session!r}), ready for the operator")
            try:
                with compute_slice():  # the tick yields the cores to the threads a frame wakes (shared/scheduling.py)
                    ticks = robot_loop(pipeline, receiver, robot, audience, models.face_encoder.stream(), recorder,
                                       stop, timing, cfg.video is not None,
                                       lambda st: state_pub.put(encode_state(st)), save, log)
            finally:
                clock.close()
                receiver.close()  # no frame counts after the figures are taken
            summary = finish(ticks)  # before Zenoh's teardown: a teardown that hangs loses nothing
            finished = True
            log("robot: closing the Zenoh session")
            sub.undeclare()
            querier.undeclare()
            state_pub.undeclare()
            links.undeclare()
    finally:
        audience.close()
        if not finished:  # the loop or Zenoh failed: what was learned is kept
            recorder.close()
            save()
    stop.disarm()  # stopped: what follows (the video) may take its time
    log("robot: disconnected")
    video = None
    if cfg.video is not None and ticks.qpos:
        log(f"robot: rendering the video {cfg.video} ({len(ticks.qpos) // 2} frames) ...")
        try:
            video = render_video(ticks.qpos, cfg.video, tick_hz,
                                 progress=lambda done: log(f"robot: rendering the video: {done:.0%}"))
        except Exception as exc:  # a process edge: the session's summary and recording are kept without the video
            log(f"robot: the video could not be rendered ({type(exc).__name__}: {exc}); is MUJOCO_GL=egl set and "
                "libEGL installed?")
    if video is not None:
        summary["artifacts"]["video"] = str(video)
        write_json(summary_path, summary)
    return summary


def human_summary(s: dict[str, Any]) -> str:
    """The exit summary for a person: what happened, whether it was safe, how fast; the rest is in the file."""
    t = s["ticks"]
    total = max(sum(t.values()), 1)
    stages = s["stages_ms"]
    c2c = stages.get("capture_to_command")
    lines = [
        f"robot: {s['seconds']:.1f} s, {s['accepted']} frames accepted of {s['received']}"
        + (f" (rejected: {s['rejected']})" if s["rejected"] else ""),
        "robot: ticks " + ticks_line(s),
        f"robot: safety: executed collision points {s['executed_collision_points']}, contacts table "
        f"{s['contacts_table']} audience {s['contacts_audience']} self {s['contacts_self']}; replans "
        f"{s['replans']}, last-line cuts on {s['guard_ticks']} of {total} ticks "
        f"({100 * s['guard_ticks'] / total:.0f}%)",
        f"robot: timing: tick p99 {s['tick_ms']['p99']:.1f} ms"
        + (f", capture to command p50 {c2c['p50']:.1f} ms p99 {c2c['p99']:.1f} ms" if c2c and s["accepted"] else ""),
        "robot: " + ", ".join(f"{k} {v}" for k, v in s["artifacts"].items() if v),
    ]
    clock = s.get("operator_clock")
    if clock and clock["applied_ms"]:  # two machines whose clocks differ: say by how much the figures were corrected
        lines.insert(-1, f"robot: the operator's clock is {abs(clock['applied_ms']):.1f} ms "
                         f"{'ahead of' if clock['applied_ms'] > 0 else 'behind'} this one (within "
                         f"{clock['bound_ms']:.1f} ms); the timing above is corrected for it")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-robot`: run, then print the exit summary (JSON with --json)."""
    return entry_point("plbm-robot", RobotConfig, run, __doc__, argv, human_summary)


if __name__ == "__main__":
    raise SystemExit(main())
