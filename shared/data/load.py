"""Loading any supported recording by its file type."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from shared.data.bvh import load_bvh
from shared.data.clip import Clip
from shared.data.msrc import load_skeleton_csv
from shared.errors import DataError
from shared.tracking.video import VIDEO_SUFFIXES


def _load_bvh(path: Path, fps: float | None, units: str | None) -> list[Clip]:
    return [load_bvh(path, fps=fps, units=units)]


def _load_csv(path: Path, fps: float | None, units: str | None) -> list[Clip]:
    return [load_skeleton_csv(path, fps=fps or 30.0)]


def _load_npz(path: Path, fps: float | None, units: str | None) -> list[Clip]:
    from shared.data.corpus import load_corpus

    return load_corpus(path).clips


def _load_video(path: Path, fps: float | None, units: str | None) -> list[Clip]:
    from shared.tracking.video import track_video  # MediaPipe is imported only when a video is read

    return [track_video(path, fps=fps)]


LOADERS: dict[str, Callable[[Path, float | None, str | None], list[Clip]]] = {
    ".bvh": _load_bvh,
    ".csv": _load_csv,
    ".npz": _load_npz,
    **dict.fromkeys(VIDEO_SUFFIXES, _load_video),
}


def expand_paths(paths: list[str | Path]) -> list[Path]:
    """Files given, and the supported files inside given folders (sorted)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out.extend(sorted(f for f in p.iterdir() if f.suffix.lower() in LOADERS))
        elif p.exists():
            out.append(p)
        else:
            raise DataError("no such file or folder", p)
    return out


def load_clips(paths: list[str | Path], fps: float | None = 30.0, units: str | None = None) -> list[Clip]:
    """Load every clip from files and folders (BVH, MSRC-12 or Kinect v2 CSV, corpus npz, a video of a person)."""
    clips: list[Clip] = []
    for path in expand_paths(paths):
        loader = LOADERS.get(path.suffix.lower())
        if loader is None:
            raise DataError(f"unsupported file type {path.suffix!r}; supported: {sorted(LOADERS)}", path)
        clips.extend(loader(path, fps, units))
    return clips


