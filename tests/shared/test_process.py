"""The process edge: the scheduler request (a short slice for the thread and every thread it starts), and the stop
flag's watchdog for a stop that hangs."""

import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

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


_STUCK = textwrap.dedent("""
    import os, signal, sys, threading, time
    from shared.process import StopFlag
    stop = StopFlag(stuck_s=0.3)
    os.kill(os.getpid(), signal.SIGINT)
    assert stop.wait(5.0)
    if sys.argv[1] == "disarm":
        stop.disarm()
    threading.Event().wait(1.0)  # a stop that does not finish (a teardown that never returns)
    print("done", flush=True)
""")


@pytest.mark.parametrize("disarm", [False, True])
def test_a_stop_that_hangs_writes_every_threads_stack_and_a_finished_one_does_not(disarm: bool):
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", _STUCK, "disarm" if disarm else "hang"], capture_output=True,
                         text=True, timeout=60, cwd=root, env={**os.environ, "PYTHONPATH": str(root)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "done"  # the dump does not end the process
    dumped = "Timeout (0:00:00" in out.stderr and "most recent call first" in out.stderr
    assert dumped is not disarm, out.stderr


_CRASH = textwrap.dedent("""
    import ctypes, sys, threading
    from shared.process import cli_main

    def body():
        threading.Thread(target=threading.Event().wait, name="waiter", daemon=True).start()
        print("crashing", flush=True)
        ctypes.string_at(0)  # a segfault, as a native library's bug would

    sys.exit(cli_main("crasher", body, blas_threads=None))
""")


def test_a_process_killed_by_a_native_crash_leaves_every_threads_stack_in_its_log():
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", _CRASH], capture_output=True, text=True, timeout=60, cwd=root,
                         env={**os.environ, "PYTHONPATH": str(root)})
    assert out.returncode == -11 and out.stdout.strip() == "crashing", (out.returncode, out.stdout)
    assert "Fatal Python error: Segmentation fault" in out.stderr, out.stderr
    assert out.stderr.count("most recent call first") >= 2, out.stderr  # the crashing thread and the waiting one
    assert "in body" in out.stderr, out.stderr
