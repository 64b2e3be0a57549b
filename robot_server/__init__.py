"""The robot server (plbm-robot).

Small matrices run fastest on one BLAS thread, and the processes share two cores.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# MuJoCo renders offscreen (the video, the live page's camera) through EGL: a robot host has no display; MuJoCo
# picks its GL backend when it is imported, so this comes first
os.environ.setdefault("MUJOCO_GL", "egl")
