"""The operator's loop: capture, encode and publish one StyleFrame per frame at a fixed rate, and what it counts."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from operator_client.robot_watch import RobotWatch
from operator_client.sources import FaceSource, SkeletonSource
from operator_client.view import OperatorView
from shared.face_features import face_features
from shared.metrics import Window
from shared.models.bundle import Models
from shared.models.encoder import FRAME_HZ
from shared.process import RateTimer, StopFlag, freeze_heap, say
from shared.timeseries import StreamResampler
from shared.wire import StyleFrame

if TYPE_CHECKING:
    from operator_client.main import OperatorConfig


class Decoupling:
    """Whether the operator is decoupled now: the schedule, flipped by each keyboard or Zenoh toggle."""

    def __init__(self, schedule: list[tuple[float, float]]) -> None:
        self.schedule = schedule
        self.toggled = False
        self.toggles = 0

    def toggle(self, value: bool | None = None) -> None:
        """Flip (or set) the manual override."""
        self.toggled = (not self.toggled) if value is None else value
        self.toggles += 1

    def __call__(self, t_s: float) -> bool:
        scheduled = any(a <= t_s < b for a, b in self.schedule)
        return scheduled != self.toggled


PACED_WAIT_S = 0.2  # the longest wait for a paced source's next frame: a camera down (or slower than 5 fps) still
# lets the loop say its status, stop, and send a decoupled operator's frames (the robot recalls from them)


@dataclass
class OperatorStats:
    """What the client did."""

    frames_sent: int = 0
    frames_decoupled: int = 0
    frames_without_skeleton: int = 0  # source frames without the operator in them (a paced source: new images only)
    frames_arms_unseen: int = 0  # frames whose gesture style's window held an arm out of the camera's view
    frames_arms_away: int = 0  # frames with both arms out of the camera's view (the robot may recall their gesture)
    frames_without_face: int = 0  # frames sent without a face style (no face seen for --face-hold-s)
    non_finite: int = 0  # skeleton or face frames of a source holding NaN or Inf, dropped before the encoders
    encode_us: Window = field(default_factory=Window)  # capture and style encoding, the last hour
    publish_us: Window = field(default_factory=Window)  # the frame's msgpack encoding and the Zenoh put
    late_ms: Window = field(default_factory=Window)
    ended: str = ""  # why the source stopped, when it did
    publishing_s: float = 0.0  # how long the publishing loop ran (the rate's denominator; start-up not included)

    def summary(self, run: int, seconds: float) -> dict[str, Any]:
        """The exit summary; `seconds`: the whole run, start-up (Zenoh, the models, the source) included."""
        enc = self.encode_us.values() if len(self.encode_us) else np.zeros(1)
        pub = self.publish_us.values() if len(self.publish_us) else np.zeros(1)
        late = self.late_ms.values() if len(self.late_ms) else np.zeros(1)
        loop_s = self.publishing_s or seconds
        return {"run": f"{run:016x}", "seconds": round(seconds, 2), "publishing_s": round(loop_s, 2),
                "frames_sent": self.frames_sent, "frames_decoupled": self.frames_decoupled,
                "frames_without_skeleton": self.frames_without_skeleton,
                "frames_arms_unseen": self.frames_arms_unseen, "frames_arms_away": self.frames_arms_away,
                "frames_without_face": self.frames_without_face,
                "non_finite_frames": self.non_finite,
                "rate_hz": round(self.frames_sent / max(loop_s, 1e-9), 2),
                "encode_us_p50": round(float(np.percentile(enc, 50)), 1),
                "encode_us_p99": round(float(np.percentile(enc, 99)), 1),
                "publish_us_p50": round(float(np.percentile(pub, 50)), 1),
                "publish_us_p99": round(float(np.percentile(pub, 99)), 1),
                "late_ms_p99": round(float(np.percentile(late, 99)), 2), "ended": self.ended}


def operator_loop(cfg: OperatorConfig, skeleton: SkeletonSource, face: FaceSource, models: Models, publish: Any,
                  decoupling: Decoupling, stop: StopFlag, run: int, log: Any = say,
                  robot: RobotWatch | None = None, view: OperatorView | None = None) -> OperatorStats:
    """Capture, encode and publish at a fixed rate until stopped; `publish(bytes)` sends one frame; `robot`'s word
    goes into the status line, and onto the live page (`view`)."""
    gesture_stream = models.gesture_encoder.stream()
    face_stream = models.face_encoder.stream()
    # the encoders take frames at the rate they were trained at, whatever the source's (a 15 fps webcam's 25-frame
    # window would span 1.7 s, not 0.83): each source frame gives them the grid frames up to its time
    gesture_grid, face_grid = StreamResampler(FRAME_HZ), StreamResampler(FRAME_HZ)
    z_g_last: np.ndarray | None = None
    reads = 0  # frames read from a timer-paced source: its frames are its recording's at reads / its rate
    stats = OperatorStats()
    freeze_heap()  # everything is loaded: no full collection walks it while a frame is encoded
    timer = RateTimer(cfg.fps)
    t0 = time.monotonic()
    last_status = t0
    seq = 0
    z_f: np.ndarray | None = None
    window = models.gesture_encoder.config.window_frames
    unseen_left = 0  # frames until the gesture style's window holds no frame with an arm out of view
    face_seen_s = -np.inf
    fresh = not skeleton.paced  # whether the source has a new frame (a paced one may wake without one; none yet)
    while not stop:
        now = time.monotonic()
        t_s = now - t0
        if cfg.duration_s is not None and t_s >= cfg.duration_s:
            break
        t_start = time.perf_counter_ns()
        t_capture = time.time_ns()
        feats = skeleton.read()
        extras = skeleton.extras()
        reads += 1
        t_frame_s = extras.get("t_ns", t_capture) / 1e9 if skeleton.paced else reads / (skeleton.rate_hz or cfg.fps)
        resting = extras.get("resting", ())  # the arms out of the camera's view, sent at rest
        both_away = len(set(resting)) == 2
        for line in skeleton.notes():
            log(f"operator: {line}")
        landmarks = face.read()
        if feats is not None and not np.isfinite(feats).all():  # a NaN would spoil the encoder's next window
            feats, stats.non_finite = None, stats.non_finite + 1
        if landmarks is not None and not np.isfinite(landmarks).all():
            landmarks, stats.non_finite = None, stats.non_finite + 1
        z_g = None
        if feats is not None:
            grid = gesture_grid.push(t_frame_s, feats)
            for point in grid:
                z_g_last = gesture_stream.push(point)
            z_g = z_g_last
            unseen_left = window if resting else max(unseen_left - len(grid), 0)
        elif fresh:  # a new image without the operator in it; not a camera slower than the wait below
            stats.frames_without_skeleton += 1
        if landmarks is not None:
            for point in face_grid.push(t_frame_s, face_features(landmarks[None])[0]):
                z_f = face_stream.push(point)
            face_seen_s = t_s
        face_now = z_f if t_s - face_seen_s <= cfg.face_hold_s else None
        decoupled = decoupling(t_s)
        arms_unseen = unseen_left > 0 and not decoupled
        arms_away = arms_unseen and both_away
        if z_g is not None or decoupled:
            stats.encode_us.add((time.perf_counter_ns() - t_start) / 1e3)
            head = extras.get("head")
            frame = StyleFrame(session=cfg.session, run=run, seq=seq, t_ns=extras.get("t_ns", t_capture),
                               z_g=None if decoupled else z_g, z_f=face_now,
                               pose=feats if cfg.publish_pose and feats is not None and not decoupled else None,
                               decoupled=decoupled, head=None if decoupled or head is None else head,
                               arms_unseen=arms_unseen, arms_away=arms_away,
                               stamps={**extras.get("stamps", {}), "encoded": time.time_ns()})
            t_pub = time.perf_counter_ns()
            publish(frame.encode(publish_stamp=time.time_ns))  # the stamp: just before the bytes go to Zenoh
            stats.publish_us.add((time.perf_counter_ns() - t_pub) / 1e3)
            seq += 1
            stats.frames_sent += 1
            stats.frames_decoupled += int(decoupled)
            stats.frames_arms_unseen += int(arms_unseen)
            stats.frames_arms_away += int(arms_away)
            stats.frames_without_face += int(face_now is None)
        if now - last_status >= cfg.status_every_s:
            last_status = now
            log(f"operator: {stats.frames_sent} frames sent ({stats.frames_sent / max(t_s, 1e-9):.1f} Hz), "
                f"{'DECOUPLED' if decoupled else 'coupled'}, encode p50 "
                f"{np.percentile(stats.encode_us.values() if len(stats.encode_us) else [0.0], 50):.0f} µs"
                + (f"; your {' and '.join(resting)} arm{'s' * (len(resting) > 1)} out of the {skeleton.sensor}'s "
                   + ("view: the robot recalls its arms' gesture from the faces (or rests them, with nothing learned)"
                      if both_away else "view: the robot's rests") if resting else "")
                + (f"; your face not seen for {t_s - face_seen_s:.1f} s: the robot gets none"
                   if face_now is None and np.isfinite(face_seen_s) else ""))
            told = None if robot is None else robot.parts(now)
            if told is not None:
                log(f"operator: {'; '.join(told)}")
                if view is not None:
                    view.robot(told)
        if skeleton.ended:
            stats.ended = skeleton.ended
            log(f"operator: {skeleton.ended}; exiting" + (" (--loop plays a video again)"
                                                          if cfg.skeleton.startswith("video:") else ""))
            break
        if skeleton.paced:  # a camera's frames set the pace: publish each as soon as it is tracked
            fresh = skeleton.wait(PACED_WAIT_S)
        else:
            stats.late_ms.add(timer.wait(stop) * 1e3)
    stats.publishing_s = time.monotonic() - t0
    return stats
