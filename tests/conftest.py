"""Shared fixtures: where the real data lives (tests using it skip when it is absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parents[1]
BANDAI = REPO.parent / "shared" / "data" / "bandai"


@pytest.fixture
def bandai() -> Path:
    """The Bandai clips beside the checkout, or skip."""
    if not BANDAI.is_dir() or not any(BANDAI.glob("*.bvh")):
        pytest.skip("../shared/data/bandai is not here (a user's fresh clone has no ../shared)")
    return BANDAI
