"""`plbm-robot`: receive StyleFrames, run the brain at a fixed rate, drive the simulated robot, record the session."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import tyro

from robot_server.audience import AUDIENCE_SOURCES, make_audience
from robot_server.brain import Brain, BrainConfig, StyleInput, rest_style
from robot_server.recording import make_recorder
from robot_server.retarget import Retargeter, forward
from robot_server.safety import JointSafety, JointSafetyConfig
from robot_server.sim import SimRobot
from shared.associator import Associator, AssociatorConfig
from shared.boundary import DEFAULT_BOUNDARY
from shared.data.playback import ScenarioKind
from shared.loss import LossModel, make_loss
from shared.metrics import RunningJerk, Window, collision_points
from shared.models.bundle import Models
from shared.models.checkpoint import CheckpointError
from shared.policies import HoldLastPose, ReactiveClamp
from shared.process import RateTimer, StopFlag, cli_main, write_json
from shared.search import SearchConfig
from shared.wire import (
    SeqFilter,
    StyleFrame,
    WireError,
    encode_state,
    key_netem_style,
    key_operator_style,
    key_robot_state,
)
from shared.zenoh_config import ROBOT_ENDPOINT, ZenohArgs, build_config


@dataclass
class RobotConfig:
    """The robot server."""

    session: str = "default"  # Zenoh session name in the key expressions
    via_netem: bool = False  # subscribe to netem's republished frames instead of the operator's
    tick_hz: float = 30.0  # brain and control rate [Hz]
    duration_s: float | None = None  # stop after this long; None runs until SIGINT/SIGTERM
    loss_rate: float = 0.0  # in-process Bernoulli loss on the receive path (a shim for experiments)
    burst_len: float | None = None  # with --loss-rate: Gilbert-Elliott bursts of this mean length [frames]
    loss_seed: int = 0  # seed of the in-process loss decisions
    audience: str = "synthetic"  # synthetic | file:PATH (OpenFace CSV) | none: the robot camera's view of the audience
    scenario: ScenarioKind = "identity"  # the synthetic scenario (as the operator's)
    scenario_sequences: int = 2
    seed: int = 0  # scenario seed (as the operator's) and the search's seed
    models: str = "default"  # gesture checkpoint name or path prefix
    face_models: str = "default"
    associator: Path | None = Path("runs/associator.npz")  # learned associations, restored at start and saved
    associator_save_every_s: float = 10.0
    brain: BrainConfig = field(default_factory=BrainConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    max_joint_speed_rad_s: float = 4.0  # per-tick joint velocity limit on every command
    out: Path | None = None  # session folder; default runs/<time>/
    rerun: str = "file"  # file | spawn | connect ADDR | off
    video: Path | None = None  # render the robot offscreen into this .mp4 after the session
    summary: Path | None = None  # write the exit summary here (default <out>/summary.json)
    state_hz: float = 5.0  # robot/state publish rate
    status_every_s: float = 5.0
    log_seqs: bool = False  # list every accepted (run, seq) in the summary (to compare with offline loss masks)
    zenoh: ZenohArgs = field(default_factory=ZenohArgs)


@dataclass
class Received:
    """A frame that passed validation, with when it arrived."""

    frame: StyleFrame
    recv_ns: int


class Receiver:
    """The Zenoh callback's side: validate, drop per the loss shim, filter by run and seq, keep the newest.

    Never blocks Zenoh's thread for long: the work is a decode and a few comparisons under a lock.
    """

    def __init__(self, session: str, sizes: dict[str, int], loss: LossModel, log_seqs: bool = False) -> None:
        self.session = session
        self.log_seqs = log_seqs
        self.sizes = sizes
        self.loss = loss
        self.filter = SeqFilter()
        self._lock = threading.Lock()
        self._slot: Received | None = None
        self.received = 0
        self.accepted = 0
        self.rejected: dict[str, int] = {}
        self.shim_dropped = 0
        self.overwritten = 0
        self.latency_ms = Window()
        self.events: list[str] = []
        self.accepted_ids: list[tuple[int, int]] = []

    def on_bytes(self, data: bytes, recv_ns: int | None = None) -> None:
        """Handle one payload."""
        recv_ns = time.time_ns() if recv_ns is None else recv_ns
        with self._lock:
            self.received += 1
            try:
                frame = StyleFrame.decode(data, self.session, self.sizes)
            except WireError as exc:
                self.rejected[exc.reason] = self.rejected.get(exc.reason, 0) + 1
                return
            if self.loss.dropped(frame.run, frame.seq):
                self.shim_dropped += 1
                return
            previous_run = self.filter.run
            reason = self.filter.accept(frame, time.monotonic_ns())
            if reason is not None:
                self.rejected[reason] = self.rejected.get(reason, 0) + 1
                return
            if previous_run is not None and frame.run != previous_run:
                self.events.append(f"run {frame.run:016x} took over from {previous_run:016x}")
            self.accepted += 1
            if self.log_seqs:
                self.accepted_ids.append((frame.run, frame.seq))
            self.latency_ms.add((recv_ns - frame.t_ns) / 1e6)
            if self._slot is not None:
                self.overwritten += 1
            self._slot = Received(frame, recv_ns)

    def take(self) -> Received | None:
        """The newest accepted frame since the last take, or None."""
        with self._lock:
            out, self._slot = self._slot, None
        return out


@dataclass
class TickLog:
    """What the loop keeps for the summary, in bounded memory (the server may run for days)."""

    keep_qpos: bool = False  # joint angles of every tick, for the video (only when one is asked for)
    qpos: list[np.ndarray] = field(default_factory=list)
    tick_ms: Window = field(default_factory=Window)  # the last hour of each figure
    late_ms: Window = field(default_factory=Window)
    age_ms: Window = field(default_factory=Window)
    search_ms: Window = field(default_factory=Window)
    segments: list[list[Any]] = field(default_factory=list)  # the last MAX_SEGMENTS runs of one source
    jerk: RunningJerk = field(default_factory=RunningJerk)  # of the commanded, standardized poses
    shadow_jerk: RunningJerk = field(default_factory=RunningJerk)  # imitation + reactive clamp on the same frames
    collision_points: int = 0  # eq. (32) points of the command after the reactive clamp
    crossings_pre_clamp: int = 0  # eq. (32) points of the command before the clamp: the figure that can fail
    crossing_ticks: int = 0  # ticks with any such point
    executed_collision_points: int = 0  # eq. (32) points of the motion the simulated robot executed
    max_joint_speed_rad_s: float = 0.0  # of the commanded joint targets
    joint_limit_violations: int = 0  # ticks with a joint of the simulated robot beyond its limits

    def add_source(self, tick: int, source: str) -> None:
        """Extend the run-length record of sources."""
        if self.segments and self.segments[-1][0] == source:
            self.segments[-1][2] += 1
        else:
            self.segments.append([source, tick, 1])
            if len(self.segments) > MAX_SEGMENTS:
                del self.segments[: len(self.segments) - MAX_SEGMENTS]


MAX_SEGMENTS = 20_000


def percentiles(x: list[float] | Window) -> dict[str, float]:
    """p50 and p99 (and max) of a list or a window, rounded; zeros when empty."""
    values = x.values() if isinstance(x, Window) else np.asarray(x)
    a = values if len(values) else np.zeros(1)
    return {"p50": round(float(np.percentile(a, 50)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "max": round(float(a.max()), 3)}


def robot_loop(cfg: RobotConfig, receiver: Receiver, brain: Brain, robot: SimRobot, audience: Any, face_stream: Any,
               recorder: Any, stop: StopFlag, publish_state: Any = None, log: Any = print) -> TickLog:
    """Tick at `cfg.tick_hz` until stopped or `cfg.duration_s` passes."""
    limits = robot.limits()
    retarget = Retargeter(limits)
    safety = JointSafety(limits, robot.qpos, JointSafetyConfig(cfg.max_joint_speed_rad_s, cfg.tick_hz))
    # a shadow of the reactive baseline on the same frames, for comparing smoothness live (it commands nothing)
    shadow_hold = HoldLastPose(brain.rest)
    shadow_clamp = ReactiveClamp(brain.boundary, brain.rest, brain.geometry)
    out = TickLog(keep_qpos=cfg.video is not None)
    std = brain.dec.pose_std
    timer = RateTimer(cfg.tick_hz)
    t0 = time.monotonic()
    last_status = last_state = last_save = t0
    operator_frame = 0  # the scenario frame the operator is at (its seq), advanced by ticks between frames
    run: int | None = None
    tick = 0
    while not stop:
        now = time.monotonic()
        if cfg.duration_s is not None and now - t0 >= cfg.duration_s:
            break
        t_tick = time.perf_counter_ns()
        got = receiver.take()
        frame = None
        if got is not None:
            f = got.frame
            if f.run != run:
                run = f.run
                recorder.event(tick, f"new operator run {f.run:016x}")
            operator_frame = f.seq
            frame = StyleInput(f.z_g, f.z_f, f.decoupled, f.pose)
            out.age_ms.add((time.time_ns() - f.t_ns) / 1e6)
        else:
            operator_frame += 1
        landmarks = audience.read(operator_frame)
        z_a = None if landmarks is None else face_stream.push(landmarks)
        result = brain.tick(frame, z_a)
        previous_q = safety.last
        q = safety(retarget(result.pose))
        robot.step_tick(q)
        out.max_joint_speed_rad_s = max(out.max_joint_speed_rad_s, float(np.abs(q - previous_q).max()) * cfg.tick_hz)
        qpos = robot.qpos
        out.joint_limit_violations += int(np.any(qpos < limits.lower - 0.02) or np.any(qpos > limits.upper + 0.02))
        out.shadow_jerk.add(std.apply(shadow_clamp(shadow_hold.tick(None if frame is None else frame.pose))[0]))
        compute_ms = (time.perf_counter_ns() - t_tick) / 1e6
        out.tick_ms.add(compute_ms)
        out.add_source(tick, result.source)
        out.jerk.add(std.apply(result.pose))
        if out.keep_qpos:
            out.qpos.append(qpos)
        out.collision_points += collision_points(result.pose[None], brain.boundary, brain.geometry)
        before = 0 if result.pre_clamp is None else collision_points(result.pre_clamp[None], brain.boundary,
                                                                     brain.geometry)
        out.crossings_pre_clamp += before
        out.crossing_ticks += int(before > 0)
        out.executed_collision_points += collision_points(forward(qpos)[None], brain.boundary, brain.geometry)
        if result.search is not None:
            out.search_ms.add(result.search.elapsed_ms)
        recorder.tick(tick, pose=result.pose, operator_pose=None if frame is None else frame.pose,
                      source=result.source, style=result.style, tick_ms=compute_ms,
                      search_ms=None if result.search is None else result.search.elapsed_ms,
                      search_fitness=None if result.search is None else result.search.fitness)
        for event in receiver.events:
            recorder.event(tick, event)
            log(f"robot: {event}")
        receiver.events.clear()
        if publish_state is not None and now - last_state >= 1.0 / cfg.state_hz:
            last_state = now
            publish_state({"tick": tick, "t_ns": time.time_ns(), "source": result.source,
                           "ticks": dict(brain.counters.ticks), "received": receiver.received,
                           "accepted": receiver.accepted, "rejected": dict(receiver.rejected),
                           "replans": brain.counters.replans, "contacts": robot.contacts.as_dict(),
                           "pose": [round(float(v), 4) for v in result.pose]})
        if cfg.associator is not None and now - last_save >= cfg.associator_save_every_s:
            last_save = now
            brain.associator.save(cfg.associator)
        if now - last_status >= cfg.status_every_s:
            last_status = now
            t = brain.counters.ticks
            log(f"robot: tick {tick}, source {result.source}; fresh {t['fresh']} last {t['last']} recalled "
                f"{t['recalled']} rest {t['rest']}; rejected {sum(receiver.rejected.values())}; replans "
                f"{brain.counters.replans}; nodes {brain.associator.n}")
        out.late_ms.add(timer.wait(stop) * 1e3)
        tick += 1
    return out


def render_video(qpos: list[np.ndarray], path: Path, tick_hz: float, every: int = 2, robot_name: str = "plbm_bot"
                 ) -> Path:
    """Replay the recorded joint angles offscreen into an .mp4 (front and side views), one frame per `every` ticks.

    Rendering after the session keeps the (software, ~20 fps) renderer out of the control loop.
    """
    import cv2
    import mujoco

    sim = SimRobot(robot_name, tick_hz)
    path.parent.mkdir(parents=True, exist_ok=True)
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")  # type: ignore[attr-defined]
    writer = cv2.VideoWriter(str(path), fourcc, tick_hz / every, (640, 240))
    try:
        for q in qpos[::every]:
            sim.data.qpos[sim.qpos_adr] = q
            mujoco.mj_forward(sim.model, sim.data)
            frame = np.concatenate([sim.render("front"), sim.render("side")], axis=1)
            writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
    finally:
        writer.release()
        sim.close()
    return path


def load_associator(path: Path | None, sizes: tuple[int, int, int], log: Any) -> Associator:
    """The saved associator, or a new one when there is none (or it does not fit these models)."""
    cfg = AssociatorConfig(sizes=sizes)
    if path is not None and path.exists():
        try:
            a = Associator.load(path)
            if tuple(a.cfg.sizes) == sizes:
                log(f"robot: restored associator from {path} ({a.n} nodes)")
                return a
            log(f"robot: {path} was learned with other style sizes {a.cfg.sizes}; starting afresh")
        except CheckpointError as exc:
            log(f"robot: cannot restore the associator ({exc}); starting afresh")
    return Associator(cfg)


def run(cfg: RobotConfig, stop: StopFlag | None = None, log: Any = print) -> dict[str, Any]:
    """Build, connect, tick, and always disconnect and save; returns the exit summary."""
    import zenoh

    stop = stop if stop is not None else StopFlag()
    out_dir = cfg.out or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
    out_dir.mkdir(parents=True, exist_ok=True)
    models = Models.load(cfg.models, cfg.face_models)
    sizes = (models.face_encoder.style_size, models.face_encoder.style_size, models.gesture_encoder.style_size)
    associator = load_associator(cfg.associator, sizes, log)
    brain = Brain(models.decoder, associator, DEFAULT_BOUNDARY, rest_style(models.gesture_encoder), cfg=cfg.brain,
                  search_cfg=cfg.search)
    robot = SimRobot(tick_hz=cfg.tick_hz)
    audience = make_audience(cfg.audience, AUDIENCE_SOURCES, {"scenario": cfg.scenario, "seed": cfg.seed,
                                                               "sequences": cfg.scenario_sequences, "fps": cfg.tick_hz})
    loss = make_loss(cfg.loss_rate, cfg.burst_len, cfg.loss_seed)
    receiver = Receiver(cfg.session, {"z_g": models.gesture_encoder.style_size,
                                      "z_f": models.face_encoder.style_size}, loss, cfg.log_seqs)
    rrd = out_dir / "session.rrd"
    recorder = make_recorder(cfg.rerun, rrd, DEFAULT_BOUNDARY)
    key = key_netem_style(cfg.session) if cfg.via_netem else key_operator_style(cfg.session)
    conf = build_config(cfg.zenoh, default_listen=[ROBOT_ENDPOINT], default_connect=[])
    t_start = time.monotonic()
    try:
        with zenoh.open(conf) as session:
            sub = session.declare_subscriber(key, lambda s: receiver.on_bytes(s.payload.to_bytes()))
            state_pub = session.declare_publisher(key_robot_state(cfg.session),
                                                  congestion_control=zenoh.CongestionControl.DROP)
            log(f"robot: listening on {key}; {models.decoder.meta.get('data', 'models')}")
            try:
                ticks = robot_loop(cfg, receiver, brain, robot, audience, models.face_encoder.stream(), recorder, stop,
                                   lambda st: state_pub.put(encode_state(st)), log)
            finally:
                sub.undeclare()
                state_pub.undeclare()
    finally:
        recorder.close()
        if cfg.associator is not None:
            associator.save(cfg.associator)
    seconds = time.monotonic() - t_start
    video = render_video(ticks.qpos, cfg.video, cfg.tick_hz) if cfg.video is not None and ticks.qpos else None
    summary_path = cfg.summary or out_dir / "summary.json"
    summary = {
        "seconds": round(seconds, 2),
        "received": receiver.received,
        "accepted": receiver.accepted,
        "rejected": dict(receiver.rejected),
        "stale": receiver.rejected.get("stale", 0) + receiver.rejected.get("duplicate", 0),
        "shim_dropped": receiver.shim_dropped,
        "overwritten": receiver.overwritten,
        "ticks": dict(brain.counters.ticks),
        "replans": brain.counters.replans,
        "crossings_pre_clamp": ticks.crossings_pre_clamp,
        "crossing_ticks": ticks.crossing_ticks,
        "clamp_ticks": brain.counters.clamped,
        "collision_points": ticks.collision_points,
        "executed_collision_points": ticks.executed_collision_points,
        **{f"contacts_{k}": v for k, v in robot.contacts.as_dict().items()},
        "jerk": round(ticks.jerk.value, 5),
        "jerk_reactive_shadow": round(ticks.shadow_jerk.value, 5),
        "max_joint_speed_rad_s": round(ticks.max_joint_speed_rad_s, 3),
        "joint_limit_violations": ticks.joint_limit_violations,
        "latency_ms": percentiles(receiver.latency_ms),
        "age_at_use_ms": percentiles(ticks.age_ms),
        "tick_ms": percentiles(ticks.tick_ms),
        "timer_late_ms": percentiles(ticks.late_ms),
        "search_ms": percentiles(ticks.search_ms),
        "associator": associator.stats(),
        "source_segments": ticks.segments,
        **({"accepted_seqs": [[f"{r:016x}", q] for r, q in receiver.accepted_ids]} if cfg.log_seqs else {}),
        "artifacts": {"rrd": str(rrd) if cfg.rerun == "file" else None, "video": str(video) if video else None,
                      "summary": str(summary_path)},
    }
    write_json(summary_path, summary)
    return summary


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-robot`: run, then print the exit summary as one JSON line."""
    def body() -> None:
        cfg = tyro.cli(RobotConfig, args=argv, prog="plbm-robot", description=__doc__)
        print(json.dumps(run(cfg)))

    return cli_main("plbm-robot", body)


if __name__ == "__main__":
    raise SystemExit(main())
