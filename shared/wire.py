"""The wire format (DESIGN §3): versioned msgpack StyleFrames, validated on decode, and the Zenoh key expressions.

Decoding untrusted bytes raises `WireError` (with a short `reason` the server counts by) and nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from shared.errors import PlbmError
from shared.skeleton import NOT_TRACKED

SCHEMA_VERSION = 1
MAX_FRAME_BYTES = 8192  # a frame is about 300 bytes; anything this large is hostile
MAX_VECTOR = 512  # the largest style or pose vector we accept
MAX_STATE = 3  # a skeleton joint's tracking state: NOT_TRACKED (0), above it used (Kinect v2: 1 inferred, 2 tracked;
# the Azure Kinect's confidence: 1 low, 2 medium, 3 high)
SESSION_DEFAULT = "default"

# Key expressions: the only place they are spelled.
_KEY_OPERATOR_STYLE = "plbm/{session}/operator/style"
_KEY_NETEM_STYLE = "plbm/{session}/netem/style"
_KEY_ROBOT_STATE = "plbm/{session}/robot/state"
_KEY_OPERATOR_CONTROL = "plbm/{session}/operator/control"
_KEY_TRACKER_SKELETON = "plbm/{session}/tracker/skeleton"
_KEY_OPERATOR_CLOCK = "plbm/{session}/operator/clock"


def key_operator_style(session: str = SESSION_DEFAULT) -> str:
    """Where the operator publishes StyleFrames."""
    return _KEY_OPERATOR_STYLE.format(session=_check_session(session))


def key_netem_style(session: str = SESSION_DEFAULT) -> str:
    """Where netem republishes them (`plbm-robot --via-netem` listens here)."""
    return _KEY_NETEM_STYLE.format(session=_check_session(session))


def key_robot_state(session: str = SESSION_DEFAULT) -> str:
    """Where the robot publishes its status."""
    return _KEY_ROBOT_STATE.format(session=_check_session(session))


def key_operator_control(session: str = SESSION_DEFAULT) -> str:
    """Control messages to the operator client (decouple / couple)."""
    return _KEY_OPERATOR_CONTROL.format(session=_check_session(session))


def key_tracker_skeleton(session: str = SESSION_DEFAULT) -> str:
    """The default key an external tracker publishes raw skeleton frames on (see `SkeletonFrame`)."""
    return _KEY_TRACKER_SKELETON.format(session=_check_session(session))


def key_operator_clock(session: str = SESSION_DEFAULT) -> str:
    """The operator's clock, a queryable: its run and its time when it answers (`encode_clock`), from which the robot
    tells how the two clocks stand (`shared/clock.py`)."""
    return _KEY_OPERATOR_CLOCK.format(session=_check_session(session))


def _check_session(session: str) -> str:
    if not session or any(c in session for c in "/*$?#") or len(session) > 64:
        raise WireError("bad_session", f"session name {session!r} must be 1-64 characters without / * $ ? #")
    return session


class WireError(PlbmError):
    """Bytes that are not a valid frame; `reason` is a short counter name."""

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {message}")


def _vector(d: dict[str, Any], key: str, size: int | None, required: bool) -> np.ndarray | None:
    raw = d.get(key)
    if raw is None:
        if required:
            raise WireError("missing_field", f"{key!r} is required")
        return None
    if not isinstance(raw, bytes | bytearray):
        raise WireError("bad_type", f"{key!r} must be float32 bytes, got {type(raw).__name__}")
    if len(raw) % 4 or len(raw) // 4 > MAX_VECTOR:
        raise WireError("bad_size", f"{key!r} has {len(raw)} bytes")
    v = np.frombuffer(bytes(raw), dtype="<f4").astype(np.float64)
    if size is not None and len(v) != size:
        raise WireError("bad_size", f"{key!r} has {len(v)} values, expected {size}")
    if not np.isfinite(v).all():
        raise WireError("non_finite", f"{key!r} holds NaN or Inf")
    if np.abs(v).max(initial=0.0) > 1e4:
        raise WireError("out_of_range", f"{key!r} holds a magnitude of {np.abs(v).max():.3g}")
    return v


MAX_STAMPS = 8


def _stamps(raw: Any) -> dict[str, int] | None:
    """The optional stage times: a small map of names to non-negative integers [ns]."""
    if raw is None:
        return None
    if not isinstance(raw, dict) or len(raw) > MAX_STAMPS:
        raise WireError("bad_type", f"'stamps' must be a map of at most {MAX_STAMPS} names to times")
    for k, v in raw.items():
        if not isinstance(k, str) or len(k) > 32 or isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
            raise WireError("bad_type", f"'stamps' entry {k!r}: {v!r} is not a name and a time in ns")
    return dict(raw)


def _head(d: dict[str, Any]) -> tuple[float, float] | None:
    """The optional head angles: two finite values within half a turn."""
    v = _vector(d, "head", 2, required=False)
    if v is None:
        return None
    if np.abs(v).max() > math.pi:
        raise WireError("out_of_range", f"'head' angles {v.tolist()} beyond +-pi rad")
    return float(v[0]), float(v[1])


def _int(d: dict[str, Any], key: str, lo: int, hi: int) -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise WireError("bad_type" if v is not None else "missing_field", f"{key!r} must be an integer, got {v!r}")
    if not lo <= v <= hi:
        raise WireError("out_of_range", f"{key!r} = {v} outside [{lo}, {hi}]")
    return v


@dataclass(frozen=True)
class StyleFrame:
    """One frame from the operator: the styles of the newest window, and optionally the newest pose."""

    session: str
    run: int  # random 64-bit id of the client run
    seq: int  # +1 per frame within a run
    t_ns: int  # capture time, client clock [ns]
    z_g: np.ndarray | None  # gesture style; None while decoupled
    z_f: np.ndarray | None  # operator face style
    pose: np.ndarray | None = None  # the 18 limb-vector values of the newest frame
    decoupled: bool = False
    stamps: dict[str, int] | None = None  # optional per-stage times, client clock [ns]: e.g. "encoded", "publish"
    head: tuple[float, float] | None = None  # optional: the operator's head yaw (> 0: to their left) and pitch (> 0:
    # down) relative to their torso [rad]; receivers that predate it ignore it
    arms_unseen: bool = False  # optional: the gesture style's window holds frames in which an arm was out of the
    # camera's view and sent at rest; the robot moves by such a style but learns nothing from it (sent only when True)
    arms_away: bool = False  # optional: both arms are out of the camera's view in this frame (at a desk, the hands on
    # the keyboard), sent at rest: the robot may recall their gesture from the faces, as for a decoupled operator,
    # while the head follows (sent only when True)

    def encode(self, publish_stamp: Callable[[], int] | None = None) -> bytes:
        """The msgpack bytes; `publish_stamp()` is called last, just before serializing, for the "publish" stamp."""
        d: dict[str, Any] = {"v": SCHEMA_VERSION, "session": self.session, "run": self.run, "seq": self.seq,
                             "t_ns": self.t_ns, "decoupled": self.decoupled}
        if self.arms_unseen:
            d["arms_unseen"] = True
        if self.arms_away:
            d["arms_away"] = True
        for key in ("z_g", "z_f", "pose", "head"):
            value = getattr(self, key)
            if value is not None:
                d[key] = np.asarray(value, dtype="<f4").tobytes()
        stamps = dict(self.stamps or {})
        if publish_stamp is not None:
            stamps["publish"] = publish_stamp()
        if stamps:
            d["stamps"] = stamps
        return msgpack.packb(d, use_bin_type=True)

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview, session: str | None = None,
               sizes: dict[str, int] | None = None) -> StyleFrame:
        """Validate untrusted bytes into a frame, or raise `WireError`.

        Args:
            data: the payload.
            session: the expected session; another session's frame is rejected.
            sizes: expected vector lengths by field (`z_g`, `z_f`, `pose`).
        """
        sizes = sizes or {}
        if len(data) > MAX_FRAME_BYTES:
            raise WireError("too_large", f"{len(data)} bytes > {MAX_FRAME_BYTES}")
        try:
            d = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, max_bin_len=MAX_FRAME_BYTES,
                                max_str_len=256, max_array_len=64, max_map_len=32)
        except Exception as exc:  # msgpack raises many types on garbage: all are one kind of reject
            raise WireError("malformed", f"not msgpack ({type(exc).__name__})") from None
        if not isinstance(d, dict):
            raise WireError("malformed", f"a frame is a map, got {type(d).__name__}")
        version = d.get("v")
        if version != SCHEMA_VERSION:
            raise WireError("version", f"schema version {version!r}, expected {SCHEMA_VERSION}")
        sess = d.get("session")
        if not isinstance(sess, str):
            raise WireError("bad_type", "'session' must be a string")
        if session is not None and sess != session:
            raise WireError("wrong_session", f"frame for session {sess!r}, this is {session!r}")
        decoupled = d.get("decoupled", False)
        if not isinstance(decoupled, bool):
            raise WireError("bad_type", "'decoupled' must be a bool")
        arms_unseen, arms_away = d.get("arms_unseen", False), d.get("arms_away", False)
        for key, flag in (("arms_unseen", arms_unseen), ("arms_away", arms_away)):
            if not isinstance(flag, bool):
                raise WireError("bad_type", f"'{key}' must be a bool")
        z_g = _vector(d, "z_g", sizes.get("z_g"), required=False)
        if z_g is None and not decoupled:
            raise WireError("missing_field", "'z_g' is required unless the operator is decoupled")
        return cls(
            session=sess,
            run=_int(d, "run", 0, 2**64 - 1),
            seq=_int(d, "seq", 0, 2**64 - 1),
            t_ns=_int(d, "t_ns", 0, 2**63 - 1),
            z_g=z_g,
            z_f=_vector(d, "z_f", sizes.get("z_f"), required=False),
            pose=_vector(d, "pose", sizes.get("pose", 18), required=False),
            decoupled=decoupled,
            stamps=_stamps(d.get("stamps")),
            head=_head(d),
            arms_unseen=arms_unseen,
            arms_away=arms_away,
        )


@dataclass
class SeqFilter:
    """Accepts each run's frames in order; stale and duplicate frames are dropped.

    Takeover rule: a frame of another run takes over when the current run has been silent for `takeover_ns`
    (a restarted client resumes); while the current run is live, other runs are rejected as `other_run`.
    """

    takeover_ns: int = 300_000_000
    run: int | None = None
    last_seq: int = -1
    last_seen_ns: int = 0
    runs_seen: set[int] = field(default_factory=set)

    def accept(self, frame: StyleFrame, now_ns: int) -> str | None:
        """None when accepted, else the reason it was not."""
        if self.run is None or (frame.run != self.run and now_ns - self.last_seen_ns >= self.takeover_ns):
            if frame.run in self.runs_seen and frame.run != self.run:
                return "old_run"  # a replay of a run that already ended
            self.run, self.last_seq = frame.run, frame.seq - 1
            self.runs_seen.add(frame.run)
        if frame.run != self.run:
            return "other_run"
        if frame.seq == self.last_seq:
            return "duplicate"
        if frame.seq < self.last_seq:
            return "stale"
        self.last_seq = frame.seq
        self.last_seen_ns = now_ns
        return None


MAX_CLOCK_BYTES = 64  # a clock reply is about 25 bytes


def encode_clock(run: int, t_ns: int) -> bytes:
    """The operator's answer to a clock query: its run and its wall-clock time [ns]."""
    return msgpack.packb({"v": SCHEMA_VERSION, "run": run, "t_ns": t_ns}, use_bin_type=True)


def _unpack_map(data: bytes, limit: int, what: str) -> dict[str, Any]:
    """Untrusted bytes that must be one msgpack map of at most `limit` bytes, or `WireError`."""
    if len(data) > limit:
        raise WireError("too_large", f"{what} of {len(data)} bytes")
    try:
        d = msgpack.unpackb(bytes(data), raw=False)
    except Exception as exc:  # msgpack raises several types on garbage
        raise WireError("malformed", f"not msgpack ({type(exc).__name__})") from None
    if not isinstance(d, dict):
        raise WireError("malformed", f"{what} is a map")
    return d


def decode_clock(data: bytes) -> tuple[int, int]:
    """Inverse of `encode_clock` on untrusted bytes: (run, t_ns), or `WireError`."""
    d = _unpack_map(data, MAX_CLOCK_BYTES, "a clock reply")
    if d.get("v") != SCHEMA_VERSION:
        raise WireError("version", f"schema version {d.get('v')!r}, expected {SCHEMA_VERSION}")
    return _int(d, "run", 0, 2**64 - 1), _int(d, "t_ns", 0, 2**63 - 1)


def encode_state(state: dict[str, Any]) -> bytes:
    """The robot's status as msgpack (floats rounded; NaN becomes None)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float):
            return None if math.isnan(v) else round(v, 6)
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        if isinstance(v, np.generic):
            return clean(v.item())
        return v

    return msgpack.packb({"v": SCHEMA_VERSION, **clean(state)}, use_bin_type=True)


def decode_state(data: bytes) -> dict[str, Any]:
    """Inverse of `encode_state` on untrusted bytes (the operator reads it off the network): the map, or
    `WireError`; its fields are the reader's to check."""
    return _unpack_map(data, MAX_FRAME_BYTES, "a robot's state")


@dataclass(frozen=True)
class SkeletonFrame:
    """A raw skeleton from an external tracker (`zenoh:KEY` source): msgpack {v, t_ns, joints, names?, state?}.

    `joints` is float32 bytes of J x 3 positions [m], in `names` order (default: the Kinect v1 order of 20 joints).
    `state` (optional) is J bytes, each joint's tracking state as the Kinect SDKs give it: 0 not tracked (its position
    is not used and may be NaN), 1 inferred, 2 tracked (the Azure Kinect's confidence levels 0-3 pass as they are).
    Without it every joint is tracked.
    """

    t_ns: int
    joints: np.ndarray  # (J, 3)
    names: tuple[str, ...] | None = None
    state: np.ndarray | None = None  # (J,) uint8: 0 not tracked, 1 inferred, 2 tracked (3: the Azure Kinect's high)

    @property
    def seen(self) -> np.ndarray:
        """(J,) bool: the joints whose positions are used (tracked or inferred)."""
        if self.state is None:
            return np.ones(len(self.joints), dtype=bool)
        return np.asarray(self.state) != NOT_TRACKED

    def encode(self) -> bytes:
        """The msgpack bytes."""
        d: dict[str, Any] = {"v": SCHEMA_VERSION, "t_ns": self.t_ns,
                             "joints": np.asarray(self.joints, dtype="<f4").tobytes()}
        if self.names:
            d["names"] = list(self.names)
        if self.state is not None:
            d["state"] = np.asarray(self.state, dtype=np.uint8).tobytes()
        return msgpack.packb(d, use_bin_type=True)

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview) -> SkeletonFrame:
        """Validate untrusted bytes, or raise `WireError`."""
        if len(data) > MAX_FRAME_BYTES:
            raise WireError("too_large", f"{len(data)} bytes > {MAX_FRAME_BYTES}")
        try:
            d = msgpack.unpackb(bytes(data), raw=False, max_bin_len=MAX_FRAME_BYTES, max_str_len=64,
                                max_array_len=64, max_map_len=16)
        except Exception:
            raise WireError("malformed", "not msgpack") from None
        if not isinstance(d, dict) or d.get("v") != SCHEMA_VERSION:
            raise WireError("version", "not a version-1 skeleton frame")
        raw = d.get("joints")
        if not isinstance(raw, bytes) or len(raw) % 12 or not 0 < len(raw) // 12 <= 64:
            raise WireError("bad_size", "'joints' must be float32 bytes of J x 3")
        joints = np.frombuffer(raw, dtype="<f4").astype(np.float64).reshape(-1, 3)
        names = d.get("names")
        if names is not None and (not isinstance(names, list) or len(names) != len(joints)
                                  or not all(isinstance(n, str) for n in names)):
            raise WireError("bad_type", "'names' must list one string per joint")
        state = d.get("state")
        if state is not None:
            if not isinstance(state, bytes) or len(state) != len(joints):
                raise WireError("bad_size", "'state' must be one byte per joint")
            state = np.frombuffer(state, dtype=np.uint8).copy()
            if state.max() > MAX_STATE:
                raise WireError("out_of_range", f"'state' holds {int(state.max())}; states are 0 to {MAX_STATE}")
        used = np.ones(len(joints), dtype=bool) if state is None else state != NOT_TRACKED
        if not np.isfinite(joints[used]).all():
            raise WireError("non_finite", "'joints' holds NaN or Inf where a joint is tracked")
        return cls(_int(d, "t_ns", 0, 2**63 - 1), joints, tuple(names) if names else None, state)
