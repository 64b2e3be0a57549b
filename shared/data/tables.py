"""Reading delimited numeric tables (MSRC-12 skeleton CSV, OpenFace CSV) with file-and-line errors."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from shared.errors import DataError

_SPLIT = re.compile(r"[,\s]+")


def read_text(path: Path) -> list[str]:
    """The file's lines, or a `DataError` naming it."""
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise DataError(f"cannot read: {exc.strerror}", path) from exc


def fields(line: str) -> list[str]:
    """The values of one comma- or space-separated line (a trailing separator adds none)."""
    return [t for t in _SPLIT.split(line.strip()) if t]


def last_line_cut_short(lines: list[str], columns: int) -> int | None:
    """The number (from 1) of the last non-blank line when it has fewer than `columns` values and every value but
    its last reads as a number: a file cut off while it was written (a capture stopped, a disk full). None
    otherwise."""
    for k in range(len(lines) - 1, -1, -1):
        tokens = fields(lines[k])
        if not tokens:
            continue
        if len(tokens) >= columns:
            return None
        try:
            [float(t) for t in tokens[:-1]]
        except ValueError:
            return None
        return k + 1
    return None


def parse_rows(lines: list[str], columns: int, path: Path, first_line: int = 1) -> np.ndarray:
    """Parse rows of exactly `columns` numbers, comma- or space-separated; (N, columns).

    Blank lines are skipped; a row of the wrong width, a non-number or a NaN raises `DataError` with its line.
    """
    rows = []
    for k, line in enumerate(lines):
        text = line.strip()
        if not text:
            continue
        tokens = fields(text)
        if len(tokens) != columns:
            raise DataError(f"row has {len(tokens)} values, expected {columns}", path, first_line + k)
        try:
            values = [float(t) for t in tokens]
        except ValueError as exc:
            raise DataError(f"not a number: {exc}", path, first_line + k) from exc
        if not np.isfinite(values).all():
            raise DataError("non-finite value (NaN or Inf)", path, first_line + k)
        rows.append(values)
    if not rows:
        raise DataError("no data rows", path)
    return np.asarray(rows, dtype=np.float64)
