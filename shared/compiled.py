"""Numba's just-in-time compiler, as the project uses it: for the few numeric loops that whole-array numpy would spend
in the overhead of hundreds of small array operations (the body model's forward kinematics and clearances, the
decoder's rollout step)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])

# the float flags a vectorized loop needs: reassociation (a dot product's sum in SIMD lanes), contraction (FMA), and
# approximate reciprocals; not 'nnan'/'ninf', so a NaN still propagates and is seen downstream
VECTOR_MATH = frozenset({"nsz", "arcp", "contract", "afn", "reassoc"})


def compiled(fn: F) -> F:
    """`numba.njit`, its machine code cached beside the source (compiled once per machine), keeping the function's
    signature for the type checker. The kernels release the GIL while they run (they touch arrays only): the robot's
    Zenoh callback, which needs the GIL, is never held behind one."""
    return cast(F, njit(cache=True, nogil=True)(fn))


def compiled_vector(fn: F) -> F:
    """`compiled` for elementwise float32 loops that must run in SIMD lanes: numpy's error model (a division by zero
    gives inf, not a Python exception, whose check per element keeps LLVM from vectorizing) and `VECTOR_MATH`. Only
    for loops whose transcendentals are written out (a call to libm's scalar tanh is not vectorized: 5x slower than
    numpy's)."""
    return cast(F, njit(cache=True, nogil=True, fastmath=set(VECTOR_MATH), error_model="numpy")(fn))
