"""Checkpoint files: numpy arrays plus a JSON header in one .npz, written atomically."""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import PlbmError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


class CheckpointError(PlbmError):
    """A checkpoint is missing, of the wrong kind or version, or corrupt."""


def save_npz(path: str | Path, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> Path:
    """Write arrays and a JSON header to `path`; a crash mid-write leaves the old file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, __header__=np.array(json.dumps(header)), **arrays)  # type: ignore[arg-type]
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_npz(path: str | Path, kind: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a file written by `save_npz` and check that its header says `kind`."""
    path = Path(path)
    try:
        if path.is_file() and not zipfile.is_zipfile(path):  # numpy would take it for a pickle and say so
            raise CheckpointError(f"{path}: not a readable checkpoint (not an .npz archive)")
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["__header__"]))
            arrays = {k: z[k] for k in z.files if k != "__header__"}
    except FileNotFoundError as exc:
        raise CheckpointError(f"{path}: no such checkpoint") from exc
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({exc})") from exc
    if header.get("kind") != kind:
        raise CheckpointError(f"{path}: a {header.get('kind')!r} checkpoint, expected {kind!r}")
    return header, arrays


def resolve(name_or_path: str | Path, suffix: str) -> Path:
    """A shipped checkpoint by name (`weights/<name><suffix>`), or a path as given."""
    p = Path(name_or_path)
    if p.suffix == ".npz":
        return p
    if p.parent != Path("."):  # a path prefix such as runs/train/gesture
        return p.with_name(p.name + suffix)
    return WEIGHTS_DIR / f"{name_or_path}{suffix}"
