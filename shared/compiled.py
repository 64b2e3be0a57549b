"""Numba's just-in-time compiler, as the project uses it: for the few numeric loops that whole-array numpy would spend
in the overhead of hundreds of small array operations (the body model's forward kinematics and clearances). Not for
elementwise transcendentals over whole arrays: numpy's are vectorized, where a compiled loop calls the scalar function
(the decoder's rollout, tried this way, took 5x longer)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])


def compiled(fn: F) -> F:
    """`numba.njit`, its machine code cached beside the source (compiled once per machine), keeping the function's
    signature for the type checker."""
    return cast(F, njit(cache=True)(fn))
