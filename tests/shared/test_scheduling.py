"""The scheduler request: a short slice for the thread and every thread it starts, the computing loop's longer one."""

import sys
import threading

import pytest

from shared.scheduling import COMPUTE_SLICE_S, SCHED_SLICE_S, compute_slice, request_sched_slice, sched_slice


@pytest.mark.skipif(sys.platform != "linux", reason="a Linux scheduler request")
def test_the_scheduler_slice_is_taken_by_the_thread_and_the_threads_it_starts():
    default = request_sched_slice(0.0)  # the kernel's own slice, read back
    if default is None:
        pytest.skip("this kernel or architecture takes no slice request")
    try:
        assert request_sched_slice(SCHED_SLICE_S) == pytest.approx(SCHED_SLICE_S)
        seen: list[float | None] = []

        t = threading.Thread(target=lambda: seen.append(sched_slice()))  # started afterwards, as Zenoh's are
        t.start()
        t.join()
        assert seen == [pytest.approx(SCHED_SLICE_S)]
        assert default > SCHED_SLICE_S  # the default is the longer one (0.7-3 ms)
    finally:
        request_sched_slice(0.0)


@pytest.mark.skipif(sys.platform != "linux", reason="a Linux scheduler request")
def test_a_computing_loop_takes_the_longer_slice_and_gives_it_back_while_the_network_threads_keep_the_short():
    if request_sched_slice(SCHED_SLICE_S) is None:
        pytest.skip("this kernel or architecture takes no slice request")
    try:
        seen: list[float | None] = []
        go = threading.Event()

        def network() -> None:  # started before the loop, as Zenoh's threads are
            go.wait(5.0)
            seen.append(sched_slice())

        t = threading.Thread(target=network)
        t.start()
        with compute_slice() as inside:
            assert inside is not None and inside > SCHED_SLICE_S and sched_slice() == pytest.approx(inside)
            if COMPUTE_SLICE_S > 0:
                assert inside == pytest.approx(COMPUTE_SLICE_S)
            go.set()
            t.join()
        assert seen == [pytest.approx(SCHED_SLICE_S)]
        assert sched_slice() == pytest.approx(SCHED_SLICE_S)  # the loop's thread has its own back
    finally:
        request_sched_slice(0.0)
