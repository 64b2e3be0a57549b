"""Saving and loading clips (and three-channel scenes) as one canonical .npz file."""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from shared.data.clip import Clip
from shared.data.scenarios import Scene
from shared.errors import DataError

FORMAT_VERSION = 1
_SCENE_ARRAYS = ("face_operator", "face_audience", "audience_id", "expr_operator", "expr_audience", "part")


@dataclass
class Corpus:
    """Clips, and for three-channel data the scenes that hold them."""

    clips: list[Clip]
    scenes: list[Scene] = field(default_factory=list)


def save_corpus(path: str | Path, clips: list[Clip], scenes: list[Scene] | None = None) -> Path:
    """Write clips (all at one rate) to `path` (.npz); frames of all clips are concatenated with a take index."""
    path = Path(path)
    if scenes:
        clips = [s.gesture for s in scenes]
    if not clips:
        raise DataError("nothing to save", path)
    fps = {c.fps for c in clips}
    if len(fps) != 1:
        raise DataError(f"clips at different rates {sorted(fps)}: convert with one --fps", path)
    style_names = clips[0].style_names
    arrays: dict[str, np.ndarray] = {
        "joints": np.concatenate([c.joints for c in clips]).astype(np.float32),
        "take": np.concatenate([np.full(c.frames, k, dtype=np.int32) for k, c in enumerate(clips)]),
        "style": np.concatenate([c.labels if c.labels is not None else np.full(c.frames, -1) for c in clips]
                                ).astype(np.int16),
    }
    if scenes:
        for key in _SCENE_ARRAYS:
            arrays[key] = np.concatenate([getattr(s, key) for s in scenes])
    header = {"version": FORMAT_VERSION, "fps": float(fps.pop()), "names": [c.name for c in clips],
              "formats": [c.format for c in clips], "style_names": list(style_names)}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, header=np.array(json.dumps(header)), **arrays)  # type: ignore[arg-type]
    return path


def load_corpus(path: str | Path) -> Corpus:
    """Read a file written by `save_corpus`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            data = {k: z[k] for k in z.files if k != "header"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise DataError(f"not a PLBM corpus file: {exc}", path) from exc
    if header.get("version") != FORMAT_VERSION:
        raise DataError(f"corpus version {header.get('version')}, expected {FORMAT_VERSION}", path)
    clips, scenes = [], []
    for k, name in enumerate(header["names"]):
        sel = data["take"] == k
        labels = data["style"][sel].astype(int)
        clip = Clip(name, data["joints"][sel].astype(np.float64), header["fps"], header["formats"][k],
                    labels=None if (labels < 0).all() else labels, style_names=tuple(header["style_names"]))
        clips.append(clip)
        if "face_operator" in data:
            scenes.append(Scene(clip, *(data[key][sel] for key in _SCENE_ARRAYS)))
    return Corpus(clips, scenes)
