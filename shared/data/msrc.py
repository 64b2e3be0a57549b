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
from shared.data.tables import fields, last_line_cut_short, parse_rows, read_text
from shared.errors import DataError
from shared.skeleton import (
    FEATURE_JOINTS,
    INDEX,
    JOINTS,
    KINECT_V2_JOINTS,
    MSRC12_JOINTS,
    NOT_TRACKED,
    JointMapping,
    fill_torso,
    map_joint_names,
    place_hand_tips,
    to_canonical,
)
from shared.timeseries import fill_gaps, resample
from shared.tracking.glitch import GlitchGate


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
    and tracking states (T, J) (0 not tracked, 1 inferred, 2 tracked); `DataError` on a malformed line or on
    timestamps that do not increase. A last line cut short (a capture stopped while it wrote) is left out."""
    t_s, points, state, _ = _read(Path(path), fmt)
    return t_s, points, state


def _read(path: Path, fmt: SkeletonCsvFormat | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int | None]:
    """`read_skeleton_csv`, and the number of the cut-short last line it left out (None: none was)."""
    fmt = fmt or sniff_format(path)
    lines = read_text(path)
    cut = last_line_cut_short(lines, fmt.columns)
    data = parse_rows(lines if cut is None else lines[: cut - 1], fmt.columns, path)
    if len(data) < 2:
        raise DataError(f"{len(data)} frame; a recording needs at least 2", path)
    t_s = (data[:, 0] - data[0, 0]) * fmt.seconds_per_tick
    if np.any(np.diff(t_s) <= 0):
        bad = int(np.argmax(np.diff(t_s) <= 0)) + 2
        raise DataError("timestamps do not increase", path, bad)
    raw = data[:, 1:].reshape(len(data), len(fmt.joints), 4)
    return t_s, raw[..., :3], raw[..., 3].astype(np.int64), cut


def load_skeleton_csv(path: str | Path, fps: float = 30.0, fmt: SkeletonCsvFormat | None = None) -> Clip:
    """Load a Kinect skeleton CSV, resampled onto a uniform `fps` grid by its own timestamps.

    Joints whose tracking state is 0 (not tracked) are interpolated from their neighbours in time; inferred joints are
    kept. Dropped frames (gaps in the timestamps) are bridged by the resampling; a last line cut short is left out
    (`meta["cut_short_line"]` has its number). A joint the file never tracks (the legs of an operator seated at a
    desk) stays unset, as a joint the format lacks would, and `meta["never_tracked"]` names it; one the gesture
    features need (`FEATURE_JOINTS`) is a `DataError` naming it. An arm joint a glitch of the sensor put where no arm
    can be (`GlitchGate`: a wrist that jumps for a frame, as a Kinect's does when an arm hides it) is filled like an
    untracked one; `meta["glitches"]` counts them.
    """
    path = Path(path)
    fmt = fmt or sniff_format(path)
    t_s, points, state, cut = _read(path, fmt)
    points = points.copy()
    points[state == NOT_TRACKED] = np.nan
    mapping = map_joint_names(fmt.joints, fmt.convention)
    glitches = _reject_glitches(t_s, points, mapping, GlitchGate())
    points = fill_gaps(points)
    never = [name for name, ok in zip(fmt.joints, np.isfinite(points).all(axis=(0, 2)), strict=True) if not ok]
    _, points = resample(t_s, points, fps)
    joints = fill_torso(place_hand_tips(to_canonical(points, mapping)))
    needed = [name for name in FEATURE_JOINTS if not np.isfinite(joints[:, INDEX[name]]).all()]
    if needed:
        source = {INDEX[name]: fmt.joints[src] for name, src in mapping.source_index.items()}
        raise DataError(f"never tracked in the whole file: {', '.join(never)}; the gesture features need "
                        f"{', '.join(source.get(INDEX[n], n) for n in needed)} (the shoulders, elbows and wrists, and "
                        "the spine's base or both hips)", path)
    cols = [src for name, src in mapping.source_index.items() if name in FEATURE_JOINTS]
    tracked = float(np.mean((state[:, cols] != NOT_TRACKED).all(axis=1)))  # frames whose feature joints are tracked
    return Clip(path.stem, joints, fps, fmt.name, mapping,
                meta={"source_fps": float(1 / np.median(np.diff(t_s))), "tracked_frac": round(tracked, 4),
                      "never_tracked": never, "glitches": glitches,
                      **({"cut_short_line": cut} if cut is not None else {})})


def _reject_glitches(t_s: np.ndarray, points: np.ndarray, mapping: JointMapping, gate: GlitchGate) -> int:
    """Unset (NaN, in place) the arm joints of `points` (T, J, 3) that `gate` takes for a sensor's glitches, frame by
    frame at `t_s`, so they are filled from their neighbours in time as untracked ones are; how many it unset."""
    source = np.array([mapping.source_index.get(name, -1) for name in JOINTS])  # canonical -> source column
    canonical = fill_torso(to_canonical(points, mapping))
    for k in range(len(t_s)):
        seen = np.isfinite(canonical[k]).all(axis=1)
        rejected = seen & ~gate(canonical[k], seen, float(t_s[k])) & (source >= 0)
        points[k, source[rejected]] = np.nan
    return gate.rejected


def load_msrc12(path: str | Path, fps: float = 30.0) -> Clip:
    """Load an MSRC-12 skeleton file (see `load_skeleton_csv`)."""
    return load_skeleton_csv(path, fps, MSRC12)


def load_kinect2(path: str | Path, fps: float = 30.0) -> Clip:
    """Load a KinectReader (Kinect v2) skeleton file (see `load_skeleton_csv`)."""
    return load_skeleton_csv(path, fps, KINECT2)
