"""Kinect skeleton CSVs: MSRC-12 (Kinect v1) and KinectReader (Kinect v2), one frame per line.

MSRC-12: time [s] then 20 joints x (x, y, z, tracking state). KinectReader: a sensor timestamp in 100 ns units, then
25 joints x (x, y, z, tracking state 0 not tracked / 1 inferred / 2 tracked), a trailing comma. The format is told by
the number of values on a line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.data.clip import Clip
from shared.data.tables import fields, parse_rows, read_text
from shared.errors import DataError
from shared.skeleton import (
    KINECT_V2_JOINTS,
    MSRC12_JOINTS,
    NOT_TRACKED,
    fill_torso,
    map_joint_names,
    place_hand_tips,
    to_canonical,
)
from shared.timeseries import fill_gaps, resample


@dataclass(frozen=True)
class SkeletonCsvFormat:
    """One Kinect CSV layout."""

    name: str  # the clip's `format`
    joints: tuple[str, ...]  # joint names in file order
    convention: str  # the skeleton convention of `map_joint_names`
    seconds_per_tick: float  # the unit of the time column

    @property
    def columns(self) -> int:
        """Values per line."""
        return 1 + 4 * len(self.joints)


MSRC12 = SkeletonCsvFormat("msrc12", MSRC12_JOINTS, "kinect_v1", 1.0)
KINECT2 = SkeletonCsvFormat("kinect2", KINECT_V2_JOINTS, "kinect_v2", 1e-7)
FORMATS: dict[int, SkeletonCsvFormat] = {f.columns: f for f in (MSRC12, KINECT2)}  # told apart by their width


def sniff_format(path: Path) -> SkeletonCsvFormat:
    """The format of a skeleton CSV from its first data line's width, or a `DataError` naming both."""
    for k, line in enumerate(read_text(path)):
        tokens = fields(line)
        if tokens:
            fmt = FORMATS.get(len(tokens))
            if fmt is None:
                known = ", ".join(f"{f.name} ({c})" for c, f in FORMATS.items())
                raise DataError(f"row has {len(tokens)} values; a skeleton CSV has {known}", path, k + 1)
            return fmt
    raise DataError("no data rows", path)


def read_skeleton_csv(path: str | Path, fmt: SkeletonCsvFormat | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A Kinect skeleton CSV as it is: times from the first frame [s] (T,), points (T, J, 3) in `fmt.joints` order
    and tracking states (T, J) (0 not tracked, 1 inferred, 2 tracked); `DataError` on timestamps that do not
    increase."""
    path = Path(path)
    fmt = fmt or sniff_format(path)
    data = parse_rows(read_text(path), fmt.columns, path)
    t_s = (data[:, 0] - data[0, 0]) * fmt.seconds_per_tick
    if np.any(np.diff(t_s) <= 0):
        bad = int(np.argmax(np.diff(t_s) <= 0)) + 2
        raise DataError("timestamps do not increase", path, bad)
    raw = data[:, 1:].reshape(len(data), len(fmt.joints), 4)
    return t_s, raw[..., :3], raw[..., 3].astype(np.int64)


def load_skeleton_csv(path: str | Path, fps: float = 30.0, fmt: SkeletonCsvFormat | None = None) -> Clip:
    """Load a Kinect skeleton CSV, resampled onto a uniform `fps` grid by its own timestamps.

    Joints whose tracking state is 0 (not tracked) are interpolated from their neighbours in time; inferred joints are
    kept. Dropped frames (gaps in the timestamps) are bridged by the resampling.
    """
    path = Path(path)
    fmt = fmt or sniff_format(path)
    t_s, points, state = read_skeleton_csv(path, fmt)
    points = points.copy()
    points[state == NOT_TRACKED] = np.nan
    points = fill_gaps(points)
    if not np.isfinite(points).all():
        raise DataError("a joint is never tracked in the whole file", path)
    mapping = map_joint_names(fmt.joints, fmt.convention)
    _, points = resample(t_s, points, fps)
    joints = fill_torso(place_hand_tips(to_canonical(points, mapping)))
    tracked = float(np.mean(state != NOT_TRACKED))
    return Clip(path.stem, joints, fps, fmt.name, mapping,
                meta={"source_fps": float(1 / np.median(np.diff(t_s))), "tracked_frac": round(tracked, 4)})


def load_msrc12(path: str | Path, fps: float = 30.0) -> Clip:
    """Load an MSRC-12 skeleton file (see `load_skeleton_csv`)."""
    return load_skeleton_csv(path, fps, MSRC12)


def load_kinect2(path: str | Path, fps: float = 30.0) -> Clip:
    """Load a KinectReader (Kinect v2) skeleton file (see `load_skeleton_csv`)."""
    return load_skeleton_csv(path, fps, KINECT2)
