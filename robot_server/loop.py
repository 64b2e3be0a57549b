"""The robot's control loop: tick the pipeline at a fixed rate whatever arrives, step the simulated robot, keep the
session's figures in bounded memory; and the exit summary built from them."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from robot_server.arrivals import FrameRate, PhaseLock
from robot_server.audience import AudienceStyle
from robot_server.brain import StyleInput
from robot_server.pipeline import Pipeline
from robot_server.receiver import Receiver
from robot_server.retarget import forward
from robot_server.sim import SimRobot
from robot_server.status import Silence, burst_note, status_timing, unseen_note
from shared.metrics import RunningJerk, Window, collision_points, percentiles
from shared.models.encoder import FRAME_HZ
from shared.policies import HoldLastPose, ReactiveClamp
from shared.process import RateTimer, StopFlag, freeze_heap

MAX_SEGMENTS = 20_000


@dataclass
class TickLog:
    """What the loop keeps for the summary, in bounded memory (the server may run for days)."""

    keep_qpos: bool = False  # joint angles of every tick, for the video (only when one is asked for)
    tick_hz: float = FRAME_HZ  # the ticks' rate: at a multiple of the decoder's frames' rate the jerks are per
    # frame of that (`RunningJerk`), so they compare with a 30 Hz robot's; at another rate, per tick
    qpos: list[np.ndarray] = field(default_factory=list)
    tick_ms: Window = field(default_factory=Window)  # the last hour of each figure
    late_ms: Window = field(default_factory=Window)
    age_ms: Window = field(default_factory=Window)  # capture -> used by a tick
    handover_ms: Window = field(default_factory=Window)  # arrived in the callback -> taken by a tick
    capture_to_command_ms: Window = field(default_factory=Window)  # capture -> joint targets sent to the robot
    search_ms: Window = field(default_factory=Window)
    phase_locked_ticks: int = 0  # ticks whose phase followed the frames' arrivals (`PhaseLock`)
    frame_rate: FrameRate | None = None  # the operator's capture rate, from its frames (set by the loop)
    segments: list[list[Any]] = field(default_factory=list)  # the last MAX_SEGMENTS runs of one source
    jerk: RunningJerk = field(init=False)  # of the commanded, standardized poses
    executed_jerk: RunningJerk = field(init=False)  # of the motion the robot executed: what is seen
    shadow_jerk: RunningJerk = field(init=False)  # imitation + reactive clamp on the same frames
    collision_points: int = 0  # eq. (32) points of the command after the reactive clamp
    crossings_pre_clamp: int = 0  # eq. (32) points of the command before the clamp: the figure that can fail
    crossing_ticks: int = 0  # ticks with any such point
    executed_collision_points: int = 0  # eq. (32) points of the motion the simulated robot executed
    max_joint_speed_rad_s: float = 0.0  # of the commanded joint targets
    joint_limit_violations: int = 0  # ticks with a joint of the simulated robot beyond its limits
    head_frames: int = 0  # fresh frames that carried the operator's head
    neck_lo: np.ndarray = field(default_factory=lambda: np.zeros(2))  # the neck's commanded range (yaw, pitch) [rad]
    neck_hi: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        ratio = self.tick_hz / FRAME_HZ
        every = round(ratio) if ratio > 1 and abs(ratio - round(ratio)) < 1e-6 else 1
        self.jerk, self.executed_jerk, self.shadow_jerk = (RunningJerk(every) for _ in range(3))

    def add_source(self, tick: int, source: str) -> None:
        """Extend the run-length record of sources."""
        if self.segments and self.segments[-1][0] == source:
            self.segments[-1][2] += 1
        else:
            self.segments.append([source, tick, 1])
            if len(self.segments) > MAX_SEGMENTS:
                del self.segments[: len(self.segments) - MAX_SEGMENTS]


@dataclass(frozen=True)
class LoopTiming:
    """How long the loop runs and how often it reports."""

    duration_s: float | None = None  # stop after this long; None runs until stopped
    state_hz: float = 5.0  # robot/state publish rate
    status_every_s: float = 5.0  # one status line this often
    save_every_s: float = 10.0  # save the associator this often
    phase_lock: bool = True  # place the ticks just after the frames arrive (`PhaseLock`): the rate stays fixed


def robot_loop(pipeline: Pipeline, receiver: Receiver, robot: SimRobot, audience: Any, face_stream: Any,
               recorder: Any, stop: StopFlag, timing: LoopTiming = LoopTiming(), keep_qpos: bool = False,
               publish_state: Callable[[dict[str, Any]], None] | None = None,
               save_associator: Callable[[], None] | None = None, log: Callable[[str], None] = print) -> TickLog:
    """Tick at the pipeline's rate until stopped or `timing.duration_s` passes."""
    brain = pipeline.brain
    tick_hz = pipeline.cfg.tick_hz
    limits = robot.limits()
    # a shadow of the reactive baseline on the same frames, for comparing smoothness live (it commands nothing)
    shadow_hold = HoldLastPose(brain.rest)
    shadow_clamp = ReactiveClamp(brain.boundary, brain.rest, brain.geometry)
    out = TickLog(keep_qpos=keep_qpos, tick_hz=tick_hz)
    std = brain.dec.pose_std
    freeze_heap()  # everything is loaded: no full collection walks it during a tick
    timer = RateTimer(tick_hz)
    lock = PhaseLock(timer.period_s) if timing.phase_lock else None
    t0 = time.monotonic()
    last_status = last_state = last_save = t0
    operator_frame = 0  # the scenario frame the operator is at (its seq), advanced by ticks between frames
    frame_rate = out.frame_rate = FrameRate(tick_hz)
    silence = Silence(brain.cfg.rest_s)
    tick = 0
    audience_style = AudienceStyle(face_stream, tick_hz)
    slowest_ms = latest_ms = 0.0  # the slowest tick and the latest wake-up since the last status line
    told_overwritten = told_accepted = told_unseen = told_away = 0  # the counts at the last status line
    while not stop:
        now = time.monotonic()
        if timing.duration_s is not None and now - t0 >= timing.duration_s:
            break
        t_tick = time.perf_counter_ns()
        got = receiver.take()
        frame = None
        if got is not None:
            f = got.frame
            operator_frame = f.seq
            frame_rate.add(f.run, f.seq, f.t_ns)
            hint = frame_rate.hint()
            if hint is not None:
                recorder.event(tick, hint)
                log(f"robot: {hint}")
            frame = StyleInput(f.z_g, f.z_f, f.decoupled, f.pose, f.head, got.lost, f.arms_unseen, f.arms_away)
            taken_ns = time.time_ns()
            age_ms = got.age_ms(taken_ns)
            if age_ms is not None:
                out.age_ms.add(age_ms)
            out.handover_ms.add((taken_ns - got.recv_ns) / 1e6)
        else:
            operator_frame += 1
        told = silence.update(now, got is not None)
        if told is not None:
            recorder.event(tick, told)
            log(f"robot: {told}")
        landmarks = audience.read(operator_frame)
        for line in audience.notes():
            log(f"robot: audience: {line}")
        z_a = audience_style(tick, landmarks)
        previous_q = pipeline.joints.safety.last
        command = pipeline.tick(frame, z_a, robot.qpos)  # the last line checks from where the arms are
        result, q = command.brain, command.q
        command_age_ms = None if got is None else got.age_ms(time.time_ns())
        if command_age_ms is not None:  # the command is out when the joint targets go to the robot (simulated here)
            out.capture_to_command_ms.add(command_age_ms)
        robot.step_tick(q)
        searched = pipeline.plan()  # the command is out: a replan takes the rest of the period
        if searched is not None:
            result.search, result.replanned = searched, True
        out.head_frames += int(frame is not None and frame.head is not None)
        out.neck_lo, out.neck_hi = np.minimum(out.neck_lo, q[:2]), np.maximum(out.neck_hi, q[:2])
        out.max_joint_speed_rad_s = max(out.max_joint_speed_rad_s, float(np.abs(q - previous_q).max()) * tick_hz)
        qpos = robot.qpos
        out.joint_limit_violations += int(np.any(qpos < limits.lower - 0.02) or np.any(qpos > limits.upper + 0.02))
        out.shadow_jerk.add(std.apply(shadow_clamp(shadow_hold.tick(None if frame is None else frame.pose))[0]))
        compute_ms = (time.perf_counter_ns() - t_tick) / 1e6
        out.tick_ms.add(compute_ms)
        slowest_ms = max(slowest_ms, compute_ms)
        out.add_source(tick, result.source)
        out.jerk.add(std.apply(result.pose))
        if out.keep_qpos:
            out.qpos.append(qpos)
        before = 0 if result.pre_clamp is None else collision_points(result.pre_clamp[None], brain.boundary,
                                                                     brain.geometry)
        # the clamp only ever changes a command that crossed: otherwise the command after it is the one before
        out.collision_points += (collision_points(result.pose[None], brain.boundary, brain.geometry)
                                 if result.clamped or result.pre_clamp is None else before)
        out.crossings_pre_clamp += before
        out.crossing_ticks += int(before > 0)
        executed = forward(qpos)
        out.executed_jerk.add(std.apply(executed))
        out.executed_collision_points += collision_points(executed[None], brain.boundary, brain.geometry)
        if result.search is not None:
            out.search_ms.add(result.search.elapsed_ms)
        recorder.tick(tick, pose=result.pose, operator_pose=None if frame is None else frame.pose,
                      operator_head=None if frame is None else frame.head, neck=q[:2],
                      stages_ms=None if got is None else got.stages_ms,
                      source=result.source, style=result.style, tick_ms=compute_ms,
                      search_ms=None if result.search is None else result.search.elapsed_ms,
                      search_fitness=None if result.search is None else result.search.fitness, qpos=qpos,
                      safety={"crossings_pre_clamp": out.crossings_pre_clamp,
                              "executed_collision_points": out.executed_collision_points,
                              "contacts": robot.contacts.table + robot.contacts.audience + robot.contacts.self,
                              "last_line_cuts": 0 if pipeline.guard is None else pipeline.guard.cut,
                              "replans": brain.counters.replans})
        for event in receiver.take_events():
            recorder.event(tick, event)
            log(f"robot: {event}")
        if publish_state is not None and now - last_state >= 1.0 / timing.state_hz:
            last_state = now
            publish_state({"tick": tick, "t_ns": time.time_ns(), "source": result.source,
                           "ticks": dict(brain.counters.ticks), "received": receiver.received,
                           "accepted": receiver.accepted, "rejected": dict(receiver.rejected),
                           **receiver.followed(),  # the operator compares them with what it sent
                           "replans": brain.counters.replans, "contacts": robot.contacts.as_dict(),
                           "pose": [round(float(v), 4) for v in result.pose]})
        if save_associator is not None and now - last_save >= timing.save_every_s:
            last_save = now
            save_associator()
        if now - last_status >= timing.status_every_s:
            last_status = now
            t = brain.counters.ticks
            log(f"robot: tick {tick}, source {result.source}; fresh {t['fresh']} last {t['last']} recalled "
                f"{t['recalled']} rest {t['rest']}; rejected {sum(receiver.rejected.values())}; replans "
                f"{brain.counters.replans}; nodes {brain.associator.n}; "
                + status_timing(slowest_ms, latest_ms, timer.period_s)
                + burst_note(receiver.overwritten - told_overwritten, receiver.accepted - told_accepted)
                + unseen_note(brain.counters.not_learned_arms_unseen - told_unseen,
                              brain.counters.recalled_arms_away - told_away))
            slowest_ms = latest_ms = 0.0
            told_overwritten, told_accepted = receiver.overwritten, receiver.accepted
            told_unseen, told_away = brain.counters.not_learned_arms_unseen, brain.counters.recalled_arms_away
        if lock is not None:
            timer.shift(lock.correction_s(receiver.arrivals(), timer.deadline))
            out.phase_locked_ticks += int(lock.locked)
        late_ms = timer.wait(stop) * 1e3
        out.late_ms.add(late_ms)
        latest_ms = max(latest_ms, late_ms)
        tick += 1
    return out


def summarize(receiver: Receiver, pipeline: Pipeline, robot: SimRobot, ticks: TickLog, seconds: float
              ) -> dict[str, Any]:
    """The exit summary's figures: counters, safety where it can fail, smoothness, timing (DESIGN §6)."""
    brain = pipeline.brain
    return {
        "seconds": round(seconds, 2),
        "tick_hz": pipeline.cfg.tick_hz,
        "hold_s": brain.cfg.hold_s,
        "rest_s": brain.cfg.rest_s,
        "received": receiver.received,
        "accepted": receiver.accepted,
        "rejected": dict(receiver.rejected),
        "stale": receiver.rejected.get("stale", 0) + receiver.rejected.get("duplicate", 0),
        "shim_dropped": receiver.shim_dropped,
        "overwritten": receiver.overwritten,
        "ticks": dict(brain.counters.ticks),
        "ticks_between_frames": brain.counters.between_frames,  # of the ticks, those between two frames (above 30 Hz)
        "decoder_mode": pipeline.cfg.decoder.mode,
        "poseless_frames": brain.counters.poseless,  # anchored: fresh frames without a pose, decoded from the style
        "replans": brain.counters.replans,
        "crossings_pre_clamp": ticks.crossings_pre_clamp,
        "crossing_ticks": ticks.crossing_ticks,
        "clamp_ticks": brain.counters.clamped,
        "collision_points": ticks.collision_points,
        "executed_collision_points": ticks.executed_collision_points,
        **{f"contacts_{k}": v for k, v in robot.contacts.as_dict().items()},
        "guard_ticks": 0 if pipeline.guard is None else pipeline.guard.cut,
        "min_clearance_m": (None if pipeline.guard is None or not np.isfinite(pipeline.guard.min_clearance_m)
                            else round(pipeline.guard.min_clearance_m, 4)),
        "jerk": round(ticks.jerk.value, 5),
        "executed_jerk": round(ticks.executed_jerk.value, 5),
        "jerk_reactive_shadow": round(ticks.shadow_jerk.value, 5),
        "max_joint_speed_rad_s": round(ticks.max_joint_speed_rad_s, 3),
        "joint_limit_violations": ticks.joint_limit_violations,
        "head": {"frames_with_head": ticks.head_frames,
                 "yaw_rad": [round(float(ticks.neck_lo[0]), 4), round(float(ticks.neck_hi[0]), 4)],
                 "pitch_rad": [round(float(ticks.neck_lo[1]), 4), round(float(ticks.neck_hi[1]), 4)]},
        "latency_ms": percentiles(receiver.latency_ms),
        "stages_ms": {**{k: percentiles(w) for k, w in receiver.stage_ms.items() if len(w)},
                      "handover": percentiles(ticks.handover_ms),
                      "capture_to_command": percentiles(ticks.capture_to_command_ms)},
        "age_at_use_ms": percentiles(ticks.age_ms),
        "tick_ms": percentiles(ticks.tick_ms),
        "timer_late_ms": percentiles(ticks.late_ms),
        "operator_clock": receiver.clock_summary(),
        "clock_replies_rejected": receiver.clock_rejected,
        "frames_awaiting_clock": receiver.awaiting_clock,
        "operator_frame_hz": (None if ticks.frame_rate is None or ticks.frame_rate.hz is None
                              else round(ticks.frame_rate.hz, 2)),
        "phase_locked_frac": round(ticks.phase_locked_ticks / max(1, sum(brain.counters.ticks.values())), 3),
        "search_ms": percentiles(ticks.search_ms),
        "associator": {**brain.associator.stats(), "learned_frames": brain.counters.learned,
                       "not_learned_arms_unseen": brain.counters.not_learned_arms_unseen,
                       "not_learned_no_face": brain.counters.not_learned_no_face,
                       "recalled_arms_away": brain.counters.recalled_arms_away},
        "source_segments": ticks.segments,
    }
