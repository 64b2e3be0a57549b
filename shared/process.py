"""What every long-running process needs: a stop flag for SIGINT/SIGTERM, a fixed-rate timer, the crash trace and
the process's settings, the entry point, and its output (`say`, JSON summaries)."""

from __future__ import annotations

import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any, TypeVar

from shared.scheduling import BLAS_THREADS, SWITCH_INTERVAL_S, limit_blas_threads, request_sched_slice

T = TypeVar("T")


STUCK_STOP_S = 30.0  # a process still running this long after SIGINT/SIGTERM writes every thread's stack to stderr


class StopFlag:
    """Set by SIGINT or SIGTERM (or by `set`); the loops poll it.

    A signal also arms a watchdog: a process that has not finished stopping `stuck_s` later (a loop or a library's
    teardown that never returns) writes every thread's stack to stderr, its log, so the hang can be found. The
    process disarms it once it has stopped and before slow work of its own (`disarm`); at exit it goes with the
    process."""

    def __init__(self, install: bool = True, stuck_s: float = STUCK_STOP_S) -> None:
        self._event = threading.Event()
        self._signalled = False  # set by the signal handler itself (lock-free)
        self.signal: int | None = None
        self.stuck_s = stuck_s
        self._armed = False
        if install and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        # A handler runs on the main thread between two bytecodes, possibly inside `Event.wait` holding the event's
        # own lock: `Event.set` here would wait for that lock forever (a robot hung on SIGTERM until killed, its
        # summary lost). So the handler only sets a plain flag, and a helper thread sets the event, which wakes a
        # waiter once the lock is free.
        self.signal = signum
        self._signalled = True
        try:
            threading.Thread(target=self._event.set, name="stop-signal", daemon=True).start()
        except RuntimeError:  # at interpreter shutdown: the flag alone (a waiter's timeout is a tick or so)
            pass
        if not self._armed:
            import faulthandler

            self._armed = True
            faulthandler.dump_traceback_later(self.stuck_s, exit=False, file=sys.stderr)

    def disarm(self) -> None:
        """Stopped: no stack dump for a slow stop."""
        if self._armed:
            import faulthandler

            faulthandler.cancel_dump_traceback_later()
            self._armed = False

    def set(self) -> None:
        """Ask the loops to stop."""
        self._event.set()

    def __bool__(self) -> bool:
        return self._signalled or self._event.is_set()

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to `timeout_s`, waking early when stopped; True if stopped."""
        return self._signalled or self._event.wait(timeout_s)


class RateTimer:
    """Deadlines at a fixed rate on the monotonic clock; a late tick does not shift the ones after it."""

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate must be positive, got {rate_hz} Hz")
        self.period_s = 1.0 / rate_hz
        self.clock = clock
        self.start = clock()
        self.ticks = 0

    @property
    def deadline(self) -> float:
        """The last deadline `wait` slept to (the start before the first) [clock s]."""
        return self.start + self.ticks * self.period_s

    def shift(self, delta_s: float) -> None:
        """Move every later deadline by `delta_s` (negative: earlier); the rate stays the same."""
        self.start += delta_s

    def wait(self, stop: StopFlag | None = None) -> float:
        """Sleep until the next deadline; returns how late we woke [s] (0 when on time)."""
        self.ticks += 1
        deadline = self.start + self.ticks * self.period_s
        now = self.clock()
        if now > deadline + self.period_s:  # far behind (a stall): skip the missed deadlines rather than burst
            missed = int((now - deadline) / self.period_s)
            self.ticks += missed
            deadline += missed * self.period_s
        delay = deadline - self.clock()
        if delay > 0:
            if stop is not None:
                stop.wait(delay)
            else:
                time.sleep(delay)
        return max(0.0, self.clock() - deadline)


STACKS_SIGNAL: int | None = getattr(signal, "SIGUSR1", None)  # `kill -USR1 PID` makes a process write every
# thread's stack to its log and go on (None where the system has no such signal)


def enable_crash_trace() -> None:
    """Have a fatal signal write every thread's stack to stderr (Python's faulthandler), and `STACKS_SIGNAL` too (the
    process then runs on), unless a host (pytest) already does or stderr is no file. Both are
    handled in C, so they work while the main thread is stuck in native code, where no Python signal handler (the
    stop flag's, its watchdog's) can run."""
    import faulthandler

    if not faulthandler.is_enabled():
        try:
            faulthandler.enable(file=sys.stderr, all_threads=True)
            if STACKS_SIGNAL is not None:
                faulthandler.register(STACKS_SIGNAL, file=sys.stderr, all_threads=True, chain=False)
        except (AttributeError, ValueError, OSError):  # stderr replaced by an object without a file descriptor
            pass  # the process runs without the trace


def tune_process(blas_threads: int | None = BLAS_THREADS) -> None:
    """The settings every process of the project runs with, at its edge and before any thread starts: a crash trace,
    the BLAS threads, the GIL's switch interval and the scheduler slice (Zenoh's threads, started later, take it
    too). A fatal signal in native code (a segfault in a library, an abort) writes every Python thread's stack to
    stderr, the process's log, before the process dies: without it such a death leaves a log that just stops."""
    enable_crash_trace()
    if blas_threads is not None:
        limit_blas_threads(blas_threads)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    request_sched_slice()


def freeze_heap() -> None:
    """Move every object alive now (the libraries, the models) out of the garbage collector's reach, once a process is
    set up and before its timed work. A full collection walks every tracked object: with torch and the models loaded
    that took 17-24 ms here, a pause that lands in a tick or a replan (the collision experiment's slowest replans);
    afterwards it walks only what the work itself keeps."""
    import gc

    gc.collect()
    gc.freeze()


def cli_main(prog: str, body: Callable[[], object], blas_threads: int | None = BLAS_THREADS) -> int:
    """Run a command's body (parse flags, do the work) with the one error policy of every entry point.

    A project error or a failure of the environment (a port in use, a missing file) is one line on stderr and exit
    code 2 or 1, never a traceback; bad flags are reported by the flag parser itself.
    """

    from shared.errors import PlbmError

    try:
        tune_process(blas_threads)
        body()
    except PlbmError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # whoever read the output has gone (`--help | head`): nothing left to tell them
        stdout_to_devnull()
        return 141  # as a process the pipe's signal ended (128 + SIGPIPE)
    except Exception as exc:  # a process edge: say what went wrong and exit cleanly
        print(f"{prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


def entry_point(prog: str, config_type: type[T], run: Callable[[T], object], description: str | None,
                argv: list[str] | None = None, human: Callable[[Any], str] | None = None) -> int:
    """The one start-up path of the processes: flags from the config dataclass, run it, then print the exit summary:
    a few lines for a person (`human`), or the JSON with `--json` (the summary file always has the JSON), with
    `cli_main`'s error policy."""
    def body() -> None:
        import json

        import tyro

        cfg = tyro.cli(config_type, args=argv, prog=prog, description=description)
        summary = run(cfg)
        print(json.dumps(summary) if human is None or getattr(cfg, "json", False) else human(summary))

    return cli_main(prog, body)


_SAY_LOCK = threading.Lock()


def stdout_to_devnull() -> None:
    """Point stdout at /dev/null, once its reader has gone: a later write, and the interpreter's flush at exit,
    then do nothing instead of raising BrokenPipeError again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout is no file (a test's capture): nothing to redirect
        pass


def say(message: str) -> None:
    """A process's log line on stdout, whole: `print` writes the text and its newline apart, so two threads (the
    loop and a Zenoh callback) could run their lines together. When the log's reader has gone (a pipe closed), the
    lines go nowhere and the process runs on: its session, what it learns and its summary file do not depend on
    who reads its log."""
    with _SAY_LOCK:
        try:
            sys.stdout.write(f"{message}\n")
            sys.stdout.flush()
        except BrokenPipeError:
            stdout_to_devnull()


def check_writable(flag: str, path: Path | None, folder: bool = False) -> None:
    """A file a process will write (a summary, what the robot learns, a video), or with `folder` a folder it writes
    into, can be written there: the folder is made now and a scratch file tried in it, so a bad path fails at the
    start with a clear error, not at the end of a session whose figures it would lose."""
    from shared.errors import ConfigError

    if path is None:
        return
    path = Path(path)
    if not folder and path.is_dir():
        raise ConfigError(f"{flag} {path}: that is a folder; give a file's name")
    where = path if folder else path.parent
    try:
        where.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=where, prefix=".plbm-write-check-"):
            pass
    except OSError as exc:
        raise ConfigError(f"{flag} {path}: cannot write there ({exc.strerror or exc})") from None


def write_json(path: Path | None, data: object) -> None:
    """Write `data` as indented JSON to `path` (folders made as needed); nothing when `path` is None."""
    import json

    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2))


