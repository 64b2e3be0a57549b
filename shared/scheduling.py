"""How the project's threads ask for the machine's cores: the BLAS threads, the GIL's switch interval, and the
kernel scheduler's slice for the network threads and for the computing ones (Linux's `sched_setattr`)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

BLAS_THREADS = 1  # the models' matrices are small: one BLAS thread is faster than two here, and leaves the other
# core to Zenoh's threads and the other processes (decoder_rollout_ms_p50: 4.6 ms with one, 5.7-5.9 ms with two)


def limit_blas_threads(n: int = BLAS_THREADS) -> None:
    """Cap the BLAS thread pool of this process (at a process edge; the pure code never does this)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=n, user_api="blas")


SWITCH_INTERVAL_S = 2e-4  # how long a thread may hold the GIL while another waits (Python's default: 5 ms): a
# Zenoh callback that arrives while the 30 Hz loop computes waits at most this long


SCHED_SLICE_S = 1e-4  # the CPU slice each thread asks the kernel's scheduler for (Linux's default: 0.7-3 ms): a
# thread woken by a frame (Zenoh's, the router's) runs within about this long while a neighbour computes, instead of
# waiting out the neighbour's slice. `plbm-lab scale`, 2 sessions on 2 cores: transport p99 1.7-3.6 ms and tick
# lateness p99 0.3 ms, against 5.4-6.6 and 2.5-3.2 with the default slice

COMPUTE_SLICE_S = 0.0  # the slice of a thread that computes at a fixed rate (the robot's tick, the operator's
# encoding), asked for by its loop: 0 is the kernel's own (1.4 ms here), longer than the network threads' short one,
# so the scheduler lets every thread woken by a frame run before the computing one, and the computing thread's own
# timer wake-up does not push in front of them. `plbm-lab scale --sessions 1 8` on 2 cores, runs alternated in pairs
# (this VM's speed changes the figures by 2x between spells, docs/deployment.md): transport p99 at 8 sessions with a
# 20 ms slice 3.6-4.7 ms against 6.2-10.1 with the short one for every thread (fast spell), 9.2 / 6.4 against 9.7 /
# 19.6 (slow spell); with a long slice for only one of the two, 5.7-10.6. With the kernel's slice 4.7 / 4.8 against
# 6.0 / 5.3 for 20 ms, its ticks less late at 8 sessions (lateness p99 15 against 21-26 ms), and at one session a
# frame waits no longer for its tick (age at use p50 2.7-5.0 ms, median 3.0, in seven runs; 20 ms 2.8-6.2, median
# 3.7, in 20; the short slice 2.8-5.0, median 3.6, in nine). Changing the slice around each sleep (short to wake,
# long to compute) kept the 9-11 ms. The operator's tracker thread (MediaPipe, on a video) is not put on it: with a
# 20 ms slice, tracking p99 49-66 ms against 36-40 and capture to command p99 108-113 against 70-76 (two runs).


class _SchedAttr(ctypes.Structure):
    """Linux's `struct sched_attr` (the first version, 56 bytes)."""

    _fields_ = [("size", ctypes.c_uint32), ("sched_policy", ctypes.c_uint32), ("sched_flags", ctypes.c_uint64),
                ("sched_nice", ctypes.c_int32), ("sched_priority", ctypes.c_uint32), ("sched_runtime", ctypes.c_uint64),
                ("sched_deadline", ctypes.c_uint64), ("sched_period", ctypes.c_uint64),
                ("sched_util_min", ctypes.c_uint32), ("sched_util_max", ctypes.c_uint32)]


_SCHED_SYSCALLS = {"x86_64": (314, 315), "aarch64": (274, 275)}  # sched_setattr, sched_getattr


def _sched_syscalls() -> tuple[int, int] | None:
    """sched_setattr's and sched_getattr's numbers here, or None where the request does not apply."""
    if sys.platform != "linux" or os.sched_getscheduler(0) != os.SCHED_OTHER:
        return None
    return _SCHED_SYSCALLS.get(os.uname().machine)


def sched_slice() -> float | None:
    """The calling thread's scheduler slice [s] (Linux), or None where it cannot be read."""
    numbers = _sched_syscalls()
    if numbers is None:
        return None
    got = _SchedAttr()
    if ctypes.CDLL(None).syscall(numbers[1], 0, ctypes.byref(got), ctypes.sizeof(_SchedAttr), 0) != 0:
        return None
    return float(got.sched_runtime) / 1e9


def request_sched_slice(seconds: float = SCHED_SLICE_S) -> float | None:
    """Ask the scheduler for a slice of `seconds` for the calling thread and the threads it starts from now on (the
    normal policy and nice value kept; 0 returns to the kernel's default). The slice the thread has then [s], or None
    where this cannot be asked (not Linux, another policy, an unknown architecture): the process runs on as it was.
    Kernels from 6.12 schedule by it (EEVDF's custom slices); older ones keep their own."""
    numbers = _sched_syscalls()
    if numbers is None:
        return None
    attr = _SchedAttr(size=ctypes.sizeof(_SchedAttr), sched_policy=os.SCHED_OTHER,
                      sched_nice=os.getpriority(os.PRIO_PROCESS, 0), sched_runtime=int(seconds * 1e9))
    if ctypes.CDLL(None).syscall(numbers[0], 0, ctypes.byref(attr), 0) != 0:
        return None
    return sched_slice()


@contextlib.contextmanager
def compute_slice(seconds: float = COMPUTE_SLICE_S) -> Iterator[float | None]:
    """The calling thread on the computing slice while inside (a fixed-rate loop's computing thread, see
    `COMPUTE_SLICE_S`; 0 is the kernel's own), its own slice back afterwards; yields the slice it has inside, or None
    where none can be asked. The threads it started before keep theirs."""
    before = sched_slice()
    got = request_sched_slice(seconds) if before is not None else None
    try:
        yield got
    finally:
        if got is not None and before is not None:
            request_sched_slice(before)
