"""OpenFace 2 landmark CSV (x_0..x_67, y_0..y_67, optional X_0..Z_67) as a face clip."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.data.tables import parse_rows, read_text
from shared.errors import DataError
from shared.timeseries import resample

NUM_LANDMARKS = 68


@dataclass
class FaceClip:
    """Face landmarks (T, 68, 2) at a uniform rate, pixel or normalized units."""

    name: str
    landmarks: np.ndarray
    fps: float
    format: str = "openface"


def load_openface(path: str | Path, fps: float = 30.0) -> FaceClip:
    """Load an OpenFace CSV; frames with `success` 0 are dropped, times come from `timestamp` when present."""
    path = Path(path)
    lines = read_text(path)
    if not lines:
        raise DataError("empty file", path)
    header = [h.strip() for h in lines[0].split(",")]
    col = {h: i for i, h in enumerate(header)}
    need = [f"{a}_{k}" for a in "xy" for k in range(NUM_LANDMARKS)]
    missing = [n for n in need if n not in col]
    if missing:
        hint = (" (a video? `--face video:PATH` tracks the face in it)"
                if path.suffix.lower() in (".mp4", ".avi", ".mov", ".mkv", ".webm") else "")
        raise DataError(f"not an OpenFace CSV: its header lacks {len(missing)} of the 136 landmark columns "
                        f"{need[0]}..{need[-1]}{hint}", path, 1)
    data = parse_rows(lines[1:], len(header), path, first_line=2)
    x = data[:, [col[f"x_{k}"] for k in range(NUM_LANDMARKS)]]
    y = data[:, [col[f"y_{k}"] for k in range(NUM_LANDMARKS)]]
    landmarks = np.stack([x, y], axis=-1)  # (T, 68, 2)
    if "timestamp" in col:
        t_s = data[:, col["timestamp"]]
    else:
        t_s = np.arange(len(data)) / fps
    if "success" in col:
        ok = data[:, col["success"]] > 0
        if not ok.any():
            raise DataError("no frame with success = 1", path)
        t_s, landmarks = t_s[ok], landmarks[ok]
    _, landmarks = resample(t_s, landmarks, fps)
    return FaceClip(path.stem, landmarks, fps)
