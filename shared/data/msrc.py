"""MSRC-12 Kinect gesture CSV: one frame per line, time [s] then 20 joints x (x, y, z, tracking state)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.data.clip import Clip
from shared.data.tables import parse_rows, read_text
from shared.errors import DataError
from shared.skeleton import MSRC12_JOINTS, fill_torso, map_joint_names, place_hand_tips, to_canonical
from shared.timeseries import fill_gaps, resample

COLUMNS = 1 + 4 * len(MSRC12_JOINTS)  # 81
NOT_TRACKED = 0


def load_msrc12(path: str | Path, fps: float = 30.0) -> Clip:
    """Load an MSRC-12 skeleton file, resampled onto a uniform `fps` grid using its timestamps.

    Joints whose tracking state is 0 (not tracked) are interpolated from their neighbours in time.
    """
    path = Path(path)
    data = parse_rows(read_text(path), COLUMNS, path)
    t_s = data[:, 0]
    if np.any(np.diff(t_s) < 0):
        bad = int(np.argmax(np.diff(t_s) < 0)) + 2
        raise DataError("timestamps go backwards", path, bad)
    raw = data[:, 1:].reshape(len(data), len(MSRC12_JOINTS), 4)
    points = raw[..., :3].copy()
    points[raw[..., 3] == NOT_TRACKED] = np.nan
    points = fill_gaps(points)
    if not np.isfinite(points).all():
        raise DataError("a joint is never tracked in the whole file", path)
    mapping = map_joint_names(MSRC12_JOINTS, "kinect_v1")
    _, points = resample(t_s, points, fps)
    joints = fill_torso(place_hand_tips(to_canonical(points, mapping)))
    return Clip(path.stem, joints, fps, "msrc12", mapping, meta={"source_fps": float(1 / np.median(np.diff(t_s)))})
