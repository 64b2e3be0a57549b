"""What `plbm-lab bench` says of the machine it measured."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.bench import blas_kernel


def _has_avx2() -> bool:
    try:
        return platform.machine() == "x86_64" and "avx2" in Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False


def test_the_blas_kernel_is_the_one_the_environment_pins() -> None:
    """OpenBLAS reads `OPENBLAS_CORETYPE` once, when numpy loads it: the bench names the core that runs, so a figure
    measured on a pinned older core is not taken for the CPU's own speed."""
    if not _has_avx2():
        pytest.skip("pinning OpenBLAS's Haswell kernels needs an x86-64 CPU with AVX2")
    env = {**os.environ, "OPENBLAS_CORETYPE": "Haswell"}
    code = "from experiments.bench import blas_kernel; print(blas_kernel())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == "Haswell"
    assert blas_kernel() != "unknown"  # this process's own BLAS is found too
