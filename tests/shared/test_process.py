"""The process edge: the stop flag's watchdog for a stop that hangs, the crash trace, the entry point's error policy and
its output."""

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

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


def test_a_stop_signal_that_lands_inside_the_flags_own_wait_does_not_deadlock():
    """A signal handler runs on the main thread between two bytecodes, possibly while `Event.wait` holds the event's
    lock (re-acquiring it on waking): the handler must not take that lock (it did: a robot hung on SIGTERM until
    killed, in `plbm-lab scale`). Here the handler runs with the lock held, as it would there."""
    from shared.process import StopFlag

    stop = StopFlag(install=False, stuck_s=600.0)
    done = threading.Event()

    def land_inside_wait() -> None:
        with stop._event._cond:  # what `Event.wait` holds between waking and returning
            stop._handle(signal.SIGTERM, None)
            assert stop  # the loops see the stop at once
        done.set()

    t = threading.Thread(target=land_inside_wait, daemon=True)
    t.start()
    t.join(5.0)
    stop.disarm()
    assert done.is_set(), "the signal handler blocked on the stop flag's own lock"
    assert stop.wait(5.0) and stop._event.wait(5.0)  # and the event is set once the lock is free, waking waiters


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


_STUCK_IN_C = textwrap.dedent("""
    import ctypes, sys
    from shared.process import cli_main

    def body():
        mutex = ctypes.create_string_buffer(64)  # a default pthread mutex, locked twice by one thread: stuck in C
        libc = ctypes.CDLL(None)
        libc.pthread_mutex_lock(mutex)
        print("stuck", flush=True)
        libc.pthread_mutex_lock(mutex)

    sys.exit(cli_main("stuck", body, blas_threads=None))
""")


def test_a_process_stuck_in_native_code_writes_its_stacks_before_the_launcher_kills_it(tmp_path):
    """SIGINT cannot reach a main thread blocked in C (no Python handler runs, so no stop-flag watchdog either);
    the launcher's stop then asks for the stacks, which are written from C, and kills the process."""
    from experiments.launch import Proc

    root = Path(__file__).resolve().parents[2]
    log = tmp_path / "stuck.log"
    with log.open("wb") as f:
        popen = subprocess.Popen([sys.executable, "-c", _STUCK_IN_C], stdout=f, stderr=subprocess.STDOUT, cwd=root,
                                 env={**os.environ, "PYTHONPATH": str(root)})
    proc = Proc("stuck", popen, log)
    try:
        proc.wait_for("stuck", 30)
        assert proc.stop(timeout_s=1.0) == -9  # SIGINT did nothing; SIGKILL did
        text = proc.text()
        assert "most recent call first" in text and "in body" in text, text
    finally:
        if popen.poll() is None:
            popen.kill()
            popen.wait(5)


def test_a_file_a_process_will_write_is_checked_where_it_goes_before_the_session(tmp_path):
    """`check_writable`: its folder is made and tried at once; a folder given for a file, or a place no file can go,
    is one clear error; nothing is left behind."""
    from shared.errors import ConfigError
    from shared.process import check_writable

    check_writable("--summary", tmp_path / "new" / "deeper" / "summary.json")
    assert (tmp_path / "new" / "deeper").is_dir() and not list((tmp_path / "new" / "deeper").iterdir())
    check_writable("--out", tmp_path / "runs" / "today", folder=True)
    assert (tmp_path / "runs" / "today").is_dir()
    check_writable("--summary", None)  # not asked for: nothing to check
    with pytest.raises(ConfigError, match="that is a folder"):
        check_writable("--summary", tmp_path)
    (tmp_path / "a-file").write_text("x")
    with pytest.raises(ConfigError, match=r"--associator .*a-file/assoc.npz: cannot write there"):
        check_writable("--associator", tmp_path / "a-file" / "assoc.npz")  # under a file, no folder can be made



@contextlib.contextmanager
def stdout_to_a_gone_reader():
    """stdout a pipe whose reading end is already closed, as when `| head` has exited (set inside the test: pytest
    puts its own capture back on sys.stdout between a fixture's set-up and the test)."""
    read, write = os.pipe()
    os.close(read)
    out, before = open(write, "w", buffering=1), sys.stdout
    sys.stdout = out
    try:
        yield out
    finally:
        sys.stdout = before
        out.close()


def test_a_log_line_to_a_reader_that_has_gone_is_dropped_and_the_process_runs_on():
    from shared.process import say

    with stdout_to_a_gone_reader() as out:
        say("robot: a line nobody reads")  # EPIPE (Python ignores SIGPIPE, so the write raises): say keeps it
        say("robot: the next one")  # stdout now leads to /dev/null
        assert os.path.samefile(f"/proc/self/fd/{out.fileno()}", os.devnull)


def test_a_command_whose_output_reader_has_gone_ends_quietly(capsys):
    from shared.process import cli_main

    def body():
        print("usage: plbm-lab ...", flush=True)

    with stdout_to_a_gone_reader():
        assert cli_main("plbm-lab", body, blas_threads=None) == 141
    assert "error" not in capsys.readouterr().err
