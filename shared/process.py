"""What every long-running process needs: a stop flag for SIGINT/SIGTERM, a fixed-rate timer, the entry point, and
the rerun web server child of the live pages."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any, TypeVar
from urllib.parse import quote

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


class RerunWebServer:
    """rerun's web viewer and its data server as a child process bound to one address (`rerun --serve-web --bind`):
    rerun 0.41's SDK serves the viewer's files on every interface, its CLI takes an address (rerun-io/rerun#5882).

    The child runs with a rerun configuration of its own in which usage analytics are off, writes its output to
    `log_path`, dies with this process (PR_SET_PDEATHSIG), and is stopped by PID in `close`.
    """

    def __init__(self, host: str, port: int, log_path: Path, memory: str = "256MiB", timeout_s: float = 60.0) -> None:
        from shared.errors import ConfigError

        self.host, self.port = host, port
        self.grpc_uri = f"rerun+http://{host}:{port + 1}/proxy"
        self.url = f"http://{host}:{port}/?url={quote(self.grpc_uri, safe='')}"
        config = log_path.parent / "rerun-config"
        config.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "XDG_CONFIG_HOME": str(config)}
        cli = rerun_cli()
        subprocess.run([*cli, "analytics", "disable"], env=env, capture_output=True, timeout=timeout_s, check=False)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with log_path.open("wb") as log:
            self.proc = subprocess.Popen(
                [*cli, "--serve-web", "--bind", host, "--port", str(port + 1), "--web-viewer-port", str(port),
                 "--newest-first", "--server-memory-limit", memory], env=env, stdout=log, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise ConfigError(f"the live view could not start on {host}:{port} (exit {self.proc.returncode}; "
                                  f"is the port free? its log: {log_path})")
            try:
                with socket.create_connection((host, port + 1), timeout=0.5):
                    return
            except OSError:
                time.sleep(0.1)
        self.close()
        raise ConfigError(f"the live view did not listen on {host}:{port + 1} within {timeout_s:g} s (log: {log_path})")

    def close(self) -> None:
        """Stop the child (SIGTERM, then SIGKILL by PID)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


def rerun_cli() -> list[str]:
    """The command of rerun's CLI: its binary itself where the wheel has one (as `python -m rerun_cli` finds it, with
    its RERUN_CLI_PATH override), so the child we stop by PID, and that dies with us, is the server; `python -m
    rerun_cli` runs the binary as a grandchild, which outlived a killed parent."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    binary = os.environ.get("RERUN_CLI_PATH") or (
        str(Path(spec.origin).parent / "rerun") if spec is not None and spec.origin else "")
    return [binary] if binary and os.access(binary, os.X_OK) else [sys.executable, "-m", "rerun_cli"]


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the parent dies (Linux prctl PR_SET_PDEATHSIG)."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)
    except OSError:  # not Linux: the child is still stopped by close()
        pass
