"""The robot server (plbm-robot).

Small matrices run fastest on one BLAS thread, and the processes share two cores.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
