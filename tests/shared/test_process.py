"""The process edge's scheduler request: a short slice for the thread and every thread it starts."""

import sys
import threading

import pytest

from shared.process import SCHED_SLICE_S, request_sched_slice, sched_slice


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
