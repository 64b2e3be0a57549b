"""Where the operator's skeleton and face come from: a registry of sources picked by `kind[:arg]`."""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.data.load import load_clips
from shared.data.openface import load_openface
from shared.errors import ConfigError, PlbmError
from shared.metrics import Window, percentiles
from shared.skeleton import JOINTS, fill_torso, map_joint_names, place_hand_tips, require_joints, to_canonical
from shared.tracking.stream import SkeletonHold, TrackingConfig
from shared.wire import SkeletonFrame, WireError

if TYPE_CHECKING:
    from operator_client.camera import LiveTracker


class SkeletonSource(ABC):
    """Yields the operator's limb-vector features (18,) once per capture frame, or None when none is new."""

    paced = False  # whether frames come at the source's own pace (a camera): the loop waits for them, not a timer
    sensor = "camera"  # what sees the operator, as the status line names it
    ended = ""  # why no more frames will come ("" while they do)

    @abstractmethod
    def read(self) -> np.ndarray | None:
        """The newest frame's features."""

    rate_hz: float | None = None  # the rate the source's frames come at (a paced one), or were recorded at, if known

    def wait(self, timeout_s: float) -> bool:
        """Block until a new frame is ready or `timeout_s` passes (paced sources); whether one is ready. A timer-paced
        source never waits: its next frame is always ready."""
        return True

    def extras(self) -> dict[str, Any]:
        """What the last frame read carries besides features: `t_ns` (capture time), `stamps`, `head` (yaw, pitch),
        `resting` (the arms out of a camera's view, sent at rest)."""
        return {}

    def notes(self) -> list[str]:
        """News for the operator since the last call (a camera lost, a camera back)."""
        return []

    def stats(self) -> dict[str, Any]:
        """The source's own figures for the exit summary."""
        return {}

    def close(self) -> None:  # noqa: B027 (most sources hold nothing)
        """Release what the source holds."""


class FaceSource(ABC):
    """Yields the operator's 68 face landmarks (68, 2) per frame, or None."""

    @abstractmethod
    def read(self) -> np.ndarray | None:
        """The newest landmarks."""

    def close(self) -> None:  # noqa: B027 (most sources hold nothing)
        """Release what the source holds."""


class Looped:
    """Frames of an array in order, from the start again at the end: what the recorded sources share."""

    def __init__(self, frames: np.ndarray) -> None:
        if len(frames) == 0:
            raise ConfigError("a source with no frames")
        self.frames = frames
        self.frame = 0

    def read(self) -> np.ndarray:
        """Next frame."""
        out = self.frames[self.frame % len(self.frames)]
        self.frame += 1
        return out


class LoopedSkeleton(Looped, SkeletonSource):
    """Recorded limb-vector features (T, 18), looped: the synthetic scenario's operator, or a recording. Its frames
    are `rate_hz` apart in the recording (None: as the client's `--fps` plays them, which the sources are made at)."""

    def __init__(self, frames: np.ndarray, rate_hz: float | None = None) -> None:
        super().__init__(frames)
        self.rate_hz = rate_hz


class LoopedFace(Looped, FaceSource):
    """Recorded face landmarks (T, 68, 2), looped: the synthetic scenario's operator face, or an OpenFace CSV."""


class NoFace(FaceSource):
    """No face camera: frames carry no face style."""

    def read(self) -> None:
        """Nothing."""
        return None


class ZenohSkeleton(SkeletonSource):
    """Raw skeleton frames (`shared.wire.SkeletonFrame`) that an external tracker publishes on a Zenoh key.

    A joint the tracker says it does not track is held, then its arm rests, as the camera tracker does
    (`SkeletonHold`, `--tracker.mapping.hold-s` and `arm-rest-s`). Frames that are no skeleton frame are counted by
    reason and said on the status line; so is a tracker that has sent nothing yet."""

    sensor = "tracker"
    paced = True  # each tracker frame goes out as soon as it arrives, not at the next tick of a timer of our own
    QUIET_S = 3.0  # no frame for this long after the start: the operator is told
    GONE_S = 2.0  # a tracker that sent frames and then none for this long is said to have stopped (as a camera is)
    TELL_EVERY_S = 5.0  # rejected frames are said at most this often

    def __init__(self, session: Any, key: str, mapping: TrackingConfig | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        mapping = mapping or TrackingConfig()
        self.key, self.clock = key, clock
        self._lock = threading.Lock()
        self._hold_lock = threading.Lock()  # Zenoh may call back on two threads at once: the hold takes one at a time
        self._ready = threading.Event()  # set while a frame waits in the slot
        self._slot: tuple[np.ndarray, tuple[str, ...], float, int] | None = None  # features, resting, arrival
        self.waited_ms = Window()  # how long a tracker frame waited here before the loop took it
        self.overwritten = 0  # tracker frames a newer one replaced before the loop took them
        self._hold = SkeletonHold(mapping.hold_s, mapping.arm_rest_s, mapping.glitch)
        self._extras: dict[str, Any] = {}
        self.frames = 0
        self.untracked = 0  # frames without both shoulders (and the hip centre) tracked or held
        self.held_joints = 0
        self.arms_resting = 0
        self.rejected: dict[str, int] = {}
        self.last_error = ""
        self._told_rejected, self._told_s = 0, -np.inf
        self._start_s = clock()
        self._quiet_told = False
        self._last_s: float | None = None  # when the last frame arrived (this source's clock)
        self._gone_since: float | None = None  # when the tracker was said to have stopped
        self._mappings: dict[tuple[str, ...] | None, Any] = {}  # joint names -> mapping, checked once per layout
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            frame = SkeletonFrame.decode(sample.payload.to_bytes())
            mapping = self._mappings.get(frame.names)
            if mapping is None:
                mapping = map_joint_names(frame.names or JOINTS)
                require_joints(mapping)
                if len(self._mappings) >= 8:  # a tracker has one layout; a publisher changing it each frame is junk
                    self._mappings.clear()
                self._mappings[frame.names] = mapping
            points = np.where(frame.seen[:, None], frame.joints, np.nan)
            with np.errstate(over="ignore", invalid="ignore"):  # float32 extremes: no features, not a warning a frame
                joints = fill_torso(place_hand_tips(to_canonical(points[None], mapping)))[0]
                with self._hold_lock:
                    kept = self._hold(joints, np.isfinite(joints).all(axis=1), self.clock())
        except Exception as exc:  # a callback that raises loses the frame silently: every failure is counted
            with self._lock:
                reason = (exc.reason if isinstance(exc, WireError) else "skeleton" if isinstance(exc, PlbmError)
                          else type(exc).__name__)
                self.rejected[reason] = self.rejected.get(reason, 0) + 1
                self.last_error = str(exc)
            return
        with self._lock:
            self.frames += 1
            self._last_s = self.clock()
            self.held_joints += kept.held
            if kept.features is None:
                self.untracked += 1
                return
            self.arms_resting += len(kept.resting)
            self.overwritten += int(self._slot is not None)
            self._slot = (kept.features, kept.resting, time.monotonic(), time.time_ns())
            self._ready.set()

    def read(self) -> np.ndarray | None:
        """The newest tracker frame, once."""
        with self._lock:
            got, self._slot = self._slot, None
            self._ready.clear()
        if got is None:
            return None
        self.waited_ms.add((time.monotonic() - got[2]) * 1e3)
        self._extras = {"t_ns": got[3], "resting": got[1]}
        return got[0]

    def wait(self, timeout_s: float) -> bool:
        """Until a tracker frame arrives or `timeout_s` passes; whether one did."""
        return self._ready.wait(timeout_s)

    def extras(self) -> dict[str, Any]:
        """The last frame read's arrival here (its capture time on this clock: a tracker's own stamp may be on a clock
        of its own) and its arms out of the tracker's view (sent at rest)."""
        return self._extras

    def notes(self) -> list[str]:
        """A tracker that has sent nothing yet; frames rejected since the last word on them."""
        now = self.clock()
        out = []
        with self._lock:
            frames, rejected, error, last_s = self.frames, sum(self.rejected.values()), self.last_error, self._last_s
        if last_s is not None and self._gone_since is None and now - last_s >= self.GONE_S:
            self._gone_since = last_s
            out.append(f"the tracker on {self.key} sent nothing for {self.GONE_S:g} s (stopped?): no frames go out, "
                       "the robot holds, recalls and rests")
        elif self._gone_since is not None and last_s is not None and last_s > self._gone_since:
            out.append(f"the tracker on {self.key} is back after {last_s - self._gone_since:.1f} s")
            self._gone_since = None
        if not self._quiet_told and not frames and not rejected and now - self._start_s >= self.QUIET_S:
            self._quiet_told = True
            out.append(f"nothing from an external tracker on {self.key} yet: a tracker publishes SkeletonFrames there "
                       "(README, 'Wire format')")
        if rejected > self._told_rejected and now - self._told_s >= self.TELL_EVERY_S:
            n = rejected - self._told_rejected
            out.append(f"{n} frame{'s' * (n > 1)} on {self.key} rejected ({rejected} in all); the last: {error}")
            self._told_rejected, self._told_s = rejected, now
        return out

    def stats(self) -> dict[str, Any]:
        """The external tracker's figures for the exit summary."""
        with self._lock:
            tracked = self.frames - self.untracked
            return {"external_tracker": {
                "key": self.key, "frames": self.frames, "untracked": self.untracked, "held_joints": self.held_joints,
                "glitches": self._hold.glitches,
                "arms_resting_frac": round(self.arms_resting / max(2 * tracked, 1), 4),
                "rejected": dict(self.rejected), "last_error": self.last_error, "overwritten": self.overwritten,
                "waited_ms": percentiles(self.waited_ms)}}

    def close(self) -> None:
        """Undeclare the subscriber."""
        self._sub.undeclare()


class TrackedSkeleton(SkeletonSource):
    """The skeleton of a person tracked in a camera or a video (`camera[:INDEX]`, `video:PATH`)."""

    paced = True

    def __init__(self, tracker: LiveTracker) -> None:
        self.tracker = tracker
        self._count = 0
        self._extras: dict[str, Any] = {}

    @property
    def ended(self) -> str:  # type: ignore[override]
        """Why the images stopped."""
        return self.tracker.ended

    @property
    def rate_hz(self) -> float | None:  # type: ignore[override]
        """The images' rate, as the camera or the video says it."""
        return self.tracker.frames.fps

    def wait(self, timeout_s: float) -> bool:
        """Until the tracker has a newer image or `timeout_s` passes; whether it has."""
        return self.tracker.wait_newer(self._count, timeout_s) is not None

    def read(self) -> np.ndarray | None:
        """The newest tracked image's features, once; None when no person (of ours) is tracked in it."""
        got = self.tracker.wait_newer(self._count, 0.0)
        if got is None:
            return None
        self._count = got.index
        t = got.tracked
        self._extras = {"t_ns": got.capture_ns, "stamps": {"track": got.track_start_ns, "tracked": got.tracked_ns},
                        "head": None if t is None else t.head, "resting": () if t is None else t.resting}
        return None if t is None else t.features

    def extras(self) -> dict[str, Any]:
        """The image's capture time, the tracker's stamps and the head's angles."""
        return self._extras

    def notes(self) -> list[str]:
        """The camera's news."""
        return self.tracker.frames.notes()

    def stats(self) -> dict[str, Any]:
        """The tracker's figures."""
        return {"tracker": self.tracker.stats()}

    def close(self) -> None:
        """Stop the camera and the tracker."""
        self.tracker.close()


class TrackedFace(FaceSource):
    """The face of the person a `LiveTracker` follows (the skeleton's tracker, or its own)."""

    def __init__(self, tracker: LiveTracker, owned: bool) -> None:
        self.tracker = tracker
        self.owned = owned
        self._count = 0

    def read(self) -> np.ndarray | None:
        """The newest tracked face, once."""
        got = self.tracker.wait_newer(self._count, 0.0)
        if got is None:
            return None
        self._count = got.index
        return None if got.tracked is None else got.tracked.face

    def close(self) -> None:
        """Stop the tracker when it is this source's own."""
        if self.owned:
            self.tracker.close()


def _tracker(spec: str, ctx: dict[str, Any]) -> LiveTracker:
    """One tracker per camera or video: the skeleton and the face of the same spec share it."""
    trackers: dict[str, LiveTracker] = ctx.setdefault("trackers", {})
    if spec not in trackers:
        from operator_client.camera import LiveTracker, open_frames

        cfg = ctx["tracker"]
        # the images start once the tracker's models are loaded (LiveTracker): a video's first second is not lost
        trackers[spec] = LiveTracker(open_frames(spec, cfg, ctx.get("loop", False), start=False), cfg,
                                     ctx.get("preview"), view=ctx.get("view"))
    return trackers[spec]


def _tracked_face(spec: str, ctx: dict[str, Any]) -> TrackedFace:
    owned = spec not in ctx.get("trackers", {})
    return TrackedFace(_tracker(spec, ctx), owned)


SourceFactory = Callable[[str, dict[str, Any]], Any]

SKELETON_SOURCES: dict[str, SourceFactory] = {
    # the synthetic operator plays the scenario frame by frame, in step with the robot's synthetic audience
    "synthetic": lambda arg, ctx: LoopedSkeleton(ctx["playback"].features),
    "file": lambda arg, ctx: LoopedSkeleton(np.concatenate([c.features() for c in load_clips([arg], fps=ctx["fps"])])),
    "zenoh": lambda arg, ctx: ZenohSkeleton(ctx["session"], arg or ctx["tracker_key"], ctx["tracker"].mapping),
    "camera": lambda arg, ctx: TrackedSkeleton(_tracker(f"camera:{arg or 0}", ctx)),
    "video": lambda arg, ctx: TrackedSkeleton(_tracker(f"video:{arg}", ctx)),
}
FACE_SOURCES: dict[str, SourceFactory] = {
    "synthetic": lambda arg, ctx: LoopedFace(ctx["playback"].face_operator),
    "file": lambda arg, ctx: LoopedFace(load_openface(arg, fps=ctx["fps"]).landmarks),
    "none": lambda arg, ctx: NoFace(),
    "camera": lambda arg, ctx: _tracked_face(f"camera:{arg or 0}", ctx),
    "video": lambda arg, ctx: _tracked_face(f"video:{arg}", ctx),
}


def make_source(spec: str, registry: dict[str, SourceFactory], ctx: dict[str, Any]) -> Any:
    """Build a source from `kind` or `kind:arg` (e.g. `file:clip.bvh`, `zenoh:plbm/default/tracker/skeleton`)."""
    kind, _, arg = spec.partition(":")
    if kind not in registry:
        raise ConfigError(f"unknown source {spec!r}; known kinds: {sorted(registry)} (e.g. file:PATH)")
    if kind in ("file", "video") and not (arg and Path(arg).exists()):
        raise ConfigError(f"source {spec!r}: no such file")
    return registry[kind](arg, ctx)
