"""A tiny BVH writer for tests: a CMU-style upper body with chosen channels, rotation order and unit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

# name, parent, offset in metres (T-pose, Y up, facing +Z: the person's left is +X)
CMU_BODY = [
    ("Hips", None, (0.0, 0.95, 0.0)),
    ("LeftUpLeg", "Hips", (0.09, -0.05, 0.0)), ("LeftLeg", "LeftUpLeg", (0.0, -0.42, 0.0)),
    ("LeftFoot", "LeftLeg", (0.0, -0.42, 0.0)), ("LeftToeBase", "LeftFoot", (0.0, -0.04, 0.12)),
    ("RightUpLeg", "Hips", (-0.09, -0.05, 0.0)), ("RightLeg", "RightUpLeg", (0.0, -0.42, 0.0)),
    ("RightFoot", "RightLeg", (0.0, -0.42, 0.0)), ("RightToeBase", "RightFoot", (0.0, -0.04, 0.12)),
    ("Spine", "Hips", (0.0, 0.25, 0.0)), ("Neck", "Spine", (0.0, 0.25, 0.0)), ("Head", "Neck", (0.0, 0.12, 0.0)),
    ("LeftShoulder", "Neck", (0.04, -0.02, 0.0)), ("LeftArm", "LeftShoulder", (0.14, 0.0, 0.0)),
    ("LeftForeArm", "LeftArm", (0.29, 0.0, 0.0)), ("LeftHand", "LeftForeArm", (0.26, 0.0, 0.0)),
    ("LeftHandIndex1", "LeftHand", (0.08, 0.0, 0.0)),
    ("RightShoulder", "Neck", (-0.04, -0.02, 0.0)), ("RightArm", "RightShoulder", (-0.14, 0.0, 0.0)),
    ("RightForeArm", "RightArm", (-0.29, 0.0, 0.0)), ("RightHand", "RightForeArm", (-0.26, 0.0, 0.0)),
    ("RightHandIndex1", "RightHand", (-0.08, 0.0, 0.0)),
]  # fmt: skip


def write_bvh(path: Path, angles_deg: dict[str, np.ndarray], frames: int, unit_m: float = 0.01,
              order: str = "ZXY", six_channels: bool = False, frame_time_s: float = 1 / 120,
              body: list = CMU_BODY, truncate_values: int = 0) -> Path:
    """Write a BVH whose joints rotate by `angles_deg[name]` (frames, 3) in `order`; others stay at zero."""
    children: dict[str | None, list[int]] = {}
    for i, (_, parent, _) in enumerate(body):
        children.setdefault(parent, []).append(i)
    lines: list[str] = ["HIERARCHY"]
    channel_of: list[tuple[str, int]] = []

    def emit(i: int, depth: int) -> None:
        name, parent, offset = body[i]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET " + " ".join(f"{v / unit_m:.6f}" for v in offset))
        rot = [f"{a}rotation" for a in order]
        chans = (["Xposition", "Yposition", "Zposition"] if parent is None or six_channels else []) + rot
        lines.append(f"{pad}  CHANNELS {len(chans)} " + " ".join(chans))
        channel_of.append((name, len(chans)))
        kids = children.get(name, [])
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0.0 0.0 0.0", pad + "  }"])
        lines.append(pad + "}")

    emit(children[None][0], 0)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time_s:.7f}"]
    offsets = {name: np.asarray(off) / unit_m for name, _, off in body}
    for f in range(frames):
        row: list[float] = []
        for name, count in channel_of:
            if count == 6:
                row.extend(offsets[name])
            rot = angles_deg.get(name)
            row.extend(rot[f] if rot is not None else (0.0, 0.0, 0.0))
        values = " ".join(f"{v:.6f}" for v in row)
        if truncate_values and f == frames - 1:
            values = " ".join(values.split()[:-truncate_values])
        lines.append(values)
    path.write_text("\n".join(lines) + "\n")
    return path
