"""BVH motion capture: parsing, vectorized forward kinematics, units detection, mapping onto the canonical layout."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared.data.clip import Clip
from shared.errors import DataError, SkeletonError
from shared.skeleton import INDEX, fill_torso, map_joint_names, place_hand_tips, require_joints, to_canonical
from shared.timeseries import resample

# Metres per file unit. CMU's BVH exports use a unit of about 0.0564 m (arm ~ 9.7 units).
UNITS_M: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "cmu": 0.056444}
TYPICAL_ARM_M = 0.53  # shoulder->elbow->wrist of an adult


@dataclass
class BvhJoint:
    """One joint of the hierarchy; end sites have no channels."""

    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0


@dataclass
class BvhMotion:
    """A parsed BVH file: hierarchy, frame time [s] and the channel matrix (F, C)."""

    joints: list[BvhJoint]
    frame_time_s: float
    data: np.ndarray

    @property
    def names(self) -> list[str]:
        """Joint names in hierarchy order."""
        return [j.name for j in self.joints]


def _rotation(axis: str, deg: np.ndarray) -> np.ndarray:
    """Rotation matrices (F, 3, 3) about one axis."""
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == "Y":
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def parse_bvh(text: str, path: str | Path = "<bvh>") -> BvhMotion:
    """Parse BVH text; raise `DataError` with the file and line on any malformation."""
    lines = text.splitlines()
    joints: list[BvhJoint] = []
    stack: list[int] = []
    n_channels = 0
    i = 0
    pending: BvhJoint | None = None
    while i < len(lines):
        tok = lines[i].split()
        i += 1
        if not tok:
            continue
        key = tok[0].upper()
        if key == "HIERARCHY":
            continue
        if key in ("ROOT", "JOINT"):
            if len(tok) < 2:
                raise DataError(f"{tok[0]} without a name", path, i)
            pending = BvhJoint(" ".join(tok[1:]), stack[-1] if stack else -1, np.zeros(3))
        elif key == "END":
            parent = stack[-1] if stack else -1
            pname = joints[parent].name if parent >= 0 else "root"
            pending = BvhJoint(f"{pname}_End", parent, np.zeros(3))
        elif key == "{":
            if pending is None:
                raise DataError("'{' with no joint before it", path, i)
            joints.append(pending)
            stack.append(len(joints) - 1)
            pending = None
        elif key == "}":
            if not stack:
                raise DataError("unbalanced '}'", path, i)
            stack.pop()
        elif key == "OFFSET":
            try:
                joints[stack[-1]].offset = np.array([float(v) for v in tok[1:4]])
            except (ValueError, IndexError) as exc:
                raise DataError(f"bad OFFSET {tok[1:]!r}", path, i) from exc
            if len(tok) != 4 or not np.isfinite(joints[stack[-1]].offset).all():
                raise DataError(f"OFFSET needs 3 finite numbers, got {tok[1:]!r}", path, i)
        elif key == "CHANNELS":
            try:
                count = int(tok[1])
            except (ValueError, IndexError) as exc:
                raise DataError("CHANNELS needs a count", path, i) from exc
            names = tok[2:]
            valid = {f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}
            if len(names) != count or any(n not in valid for n in names):
                raise DataError(f"CHANNELS {count} with names {names!r}", path, i)
            joint = joints[stack[-1]]
            joint.channels, joint.channel_start = names, n_channels
            n_channels += count
        elif key == "MOTION":
            break
        else:
            raise DataError(f"unexpected {tok[0]!r} in the hierarchy", path, i)
    else:
        raise DataError("no MOTION section (truncated file?)", path, len(lines))
    if stack:
        raise DataError("the hierarchy is not closed (missing '}')", path, i)
    if not joints:
        raise DataError("no joints in the hierarchy", path, i)

    def header(prefix: str) -> str:
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines) or not lines[i].strip().lower().startswith(prefix.lower()):
            raise DataError(f"expected '{prefix}' after MOTION", path, i + 1)
        value = lines[i].split(":", 1)[1].strip()
        i += 1
        return value

    try:
        n_frames = int(header("Frames"))
        frame_time = float(header("Frame Time"))
    except ValueError as exc:
        raise DataError(f"bad MOTION header: {exc}", path, i) from exc
    if n_frames <= 0 or not (np.isfinite(frame_time) and frame_time > 0):
        raise DataError(f"MOTION header says {n_frames} frames of {frame_time} s", path, i)
    rows = [ln for ln in lines[i : i + n_frames]]
    if len(rows) < n_frames or (rows and not rows[-1].strip()):
        raise DataError(f"truncated: header says {n_frames} frames, file has {sum(bool(r.strip()) for r in rows)}",
                        path, i + len(rows))
    data = _numbers(rows)
    if data.size != n_frames * n_channels:
        for k, row in enumerate(rows):
            if len(row.split()) != n_channels:
                raise DataError(f"frame has {len(row.split())} values, expected {n_channels}", path, i + k + 1)
        raise DataError("frame values are not all numbers", path, i + 1)
    data = data.reshape(n_frames, n_channels)
    if not np.isfinite(data).all():
        bad_row = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise DataError("non-finite value (NaN or Inf) in a frame", path, i + bad_row + 1)
    return BvhMotion(joints, frame_time, data)


def _numbers(rows: list[str]) -> np.ndarray:
    """All whitespace-separated numbers of the rows, flat; NaN where a token is not a number."""
    tokens = " ".join(rows).split()
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError:
        return np.array([_to_float(t) for t in tokens])


def _to_float(token: str) -> float:
    try:
        return float(token)
    except ValueError:
        return float("nan")


def forward_kinematics(motion: BvhMotion) -> np.ndarray:
    """World positions (F, J, 3) of every joint, in file units; all frames at once."""
    frames = len(motion.data)
    rot = np.empty((len(motion.joints), frames, 3, 3))
    pos = np.empty((len(motion.joints), frames, 3))
    for j, joint in enumerate(motion.joints):
        local_t = np.broadcast_to(joint.offset, (frames, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (frames, 3, 3)).copy()
        for c, name in enumerate(joint.channels):
            values = motion.data[:, joint.channel_start + c]
            axis, kind = name[0], name[1:]
            if kind == "position":
                local_t[:, "XYZ".index(axis)] = values
            else:
                local_r = local_r @ _rotation(axis, values)
        if joint.parent < 0:
            rot[j], pos[j] = local_r, local_t
        else:
            rot[j] = rot[joint.parent] @ local_r
            pos[j] = pos[joint.parent] + np.einsum("fij,fj->fi", rot[joint.parent], local_t)
    return pos.transpose(1, 0, 2)


def detect_units(canonical: np.ndarray) -> str:
    """The unit whose scale makes the arms (shoulder->elbow->wrist) closest to an adult's."""
    arm = []
    for side in ("Left", "Right"):
        s, e, w = (canonical[:, INDEX[f"{n}{side}"]] for n in ("Shoulder", "Elbow", "Wrist"))
        arm.append(np.linalg.norm(e - s, axis=-1) + np.linalg.norm(w - e, axis=-1))
    length = float(np.nanmedian(np.concatenate(arm)))
    if not np.isfinite(length) or length <= 0:
        raise SkeletonError("cannot detect units: the arms have zero length")
    return min(UNITS_M, key=lambda u: abs(np.log(length * UNITS_M[u] / TYPICAL_ARM_M)))


def load_bvh(path: str | Path, fps: float | None = None, units: str | None = None,
             hand_length_m: float = 0.07) -> Clip:
    """Load a BVH file as a canonical clip.

    Args:
        path: the .bvh file.
        fps: resample to this rate [Hz]; None keeps the file's rate.
        units: one of `UNITS_M`; None detects them from the skeleton's size.
        hand_length_m: wrist -> hand tip distance where the skeleton has no hand bone [m].
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror}", path) from exc
    motion = parse_bvh(text, path)
    mapping = map_joint_names(motion.names)
    try:
        require_joints(mapping)
    except SkeletonError as exc:
        raise DataError(str(exc), path) from exc
    canonical = to_canonical(forward_kinematics(motion), mapping)
    if units is None:
        units = detect_units(canonical)
    elif units not in UNITS_M:
        raise DataError(f"unknown units {units!r}; known: {sorted(UNITS_M)}", path)
    joints = fill_torso(place_hand_tips(canonical * UNITS_M[units], hand_length_m))
    src_fps = 1.0 / motion.frame_time_s
    if fps is not None and abs(fps - src_fps) > 1e-6:
        _, joints = resample(np.arange(len(joints)) / src_fps, joints, fps)
    return Clip(path.stem, joints, fps or src_fps, "bvh", mapping, meta={"units": units, "source_fps": src_fps})
