"""The robot's receive path: the Zenoh callback validates each payload, applies the loss shim, filters by run and
seq, and keeps only the newest frame for the next tick; the replies to the robot's clock queries say how each
operator run's clock stands against the robot's, for the figures that span the two."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.clock import ClockOffset
from shared.loss import LossModel
from shared.metrics import Window
from shared.wire import SeqFilter, StyleFrame, WireError, decode_clock

# The stages of a frame's way, each from one stamp to the next (the operator's clock up to "publish"): the image
# waiting for the tracker, tracking, style encoding, the publish call, then the link to this process's callback.
STAGES: tuple[tuple[str, str, str], ...] = (
    ("queue", "capture", "track"), ("tracking", "track", "tracked"), ("encoding", "tracked", "encoded"),
    ("publish", "encoded", "publish"), ("operator", "capture", "publish"), ("transport", "publish", "recv"),
)


def frame_stages_ms(frame: StyleFrame, recv_ns: int) -> dict[str, float]:
    """How long each stage of `STAGES` took for one frame [ms], for the stages its stamps span."""
    times = {**(frame.stamps or {}), "capture": frame.t_ns, "recv": recv_ns}
    if "tracked" not in times and "encoded" in times:
        times["tracked"] = frame.t_ns  # no tracker: encoding starts at the capture
    return {name: (times[b] - times[a]) / 1e6 for name, a, b in STAGES if a in times and b in times}

ARRIVALS = 150  # arrival times kept for the tick's phase lock (5 s at 30 Hz)
CLOCK_RUNS = 4  # the operator runs whose clocks are kept (the current one, and a few that may take over)
CLOCK_WAIT_S = 1.0  # a new run's frames wait this long for its clock's first reply before their latency counts: a
# run that has not answered by then (an operator from before the clock key, another publisher) counts uncorrected
CLOCK_SETTLE = 8  # a new run's clock is asked quickly until this many exchanges are in: the first alone can be
# off by up to its bound (2 ms in a test run, against 0.5 once settled), and the frames meanwhile are corrected by it


@dataclass
class Received:
    """A frame that passed validation, with when it arrived."""

    frame: StyleFrame
    recv_ns: int
    stages_ms: dict[str, float]  # its stages so far (`frame_stages_ms`)
    lost: int | None = None  # frames of its run that never arrived since the last one taken (None: a new run)
    clock_ns: int | None = 0  # the operator's clock minus the robot's in force when it arrived
    # (`ClockOffset.applied_ns`); None while its run's clock was awaited: no figure spanning the two clocks

    def age_ms(self, now_ns: int) -> float | None:
        """The frame's age at `now_ns` (the robot's wall clock) since its capture (the operator's) [ms], or None
        while its run's clock is not known."""
        return None if self.clock_ns is None else (now_ns + self.clock_ns - self.frame.t_ns) / 1e6


class Receiver:
    """The Zenoh callback's side: validate, drop per the loss shim, filter by run and seq, keep the newest.

    Never blocks Zenoh's thread for long: the work is a decode and a few comparisons under a lock.
    """

    def __init__(self, session: str, sizes: dict[str, int], loss: LossModel, log_seqs: bool = False) -> None:
        self.session = session
        self.log_seqs = log_seqs
        self.sizes = sizes
        self.loss = loss
        self.filter = SeqFilter()
        self._lock = threading.Lock()
        self._slot: Received | None = None
        self.received = 0
        self.accepted = 0
        self.rejected: dict[str, int] = {}
        self.shim_dropped = 0
        self.overwritten = 0
        self.latency_ms = Window()  # capture (the operator's t_ns) -> this callback
        # the frame's stages (`STAGES`, from its stamps) and the decode here
        self.stage_ms: dict[str, Window] = {k: Window() for k in (*(s[0] for s in STAGES), "decode")}
        self.events: list[str] = []
        self.accepted_ids: list[tuple[int, int]] = []
        self._arrivals: deque[float] = deque(maxlen=ARRIVALS)  # monotonic arrival times of the accepted frames
        self._closed = False  # set by `close`: later payloads are ignored, uncounted
        self._lost: int | None = None  # frames of the run skipped (lost, shim-dropped) since the last take
        self._clocks: dict[int, ClockOffset] = {}  # by operator run, the newest last (at most CLOCK_RUNS)
        self.clock_rejected = 0  # clock replies that were not valid
        self.awaiting_clock = 0  # accepted frames whose latency did not count: their run's clock was awaited
        self._run_since_s = 0.0  # when the run followed sent its first frame here [monotonic s]
        self.on_new_run: Callable[[], None] | None = None  # called when a run with no known clock comes to be
        # followed (the clock's probe asks at once)

    def on_sample(self, sample: Any) -> None:
        """The Zenoh callback: the arrival time first, then the payload."""
        recv_ns = time.time_ns()
        self.on_bytes(sample.payload.to_bytes(), recv_ns, time.monotonic())

    def on_bytes(self, data: bytes, recv_ns: int | None = None, recv_s: float | None = None) -> None:
        """Handle one payload that arrived at `recv_ns` (wall clock) and `recv_s` (monotonic); now when not given."""
        recv_ns = time.time_ns() if recv_ns is None else recv_ns
        recv_s = time.monotonic() if recv_s is None else recv_s
        t0 = time.perf_counter_ns()
        frame: StyleFrame | None = None
        try:  # outside the lock: the tick's `take` never waits for a decode
            frame = StyleFrame.decode(data, self.session, self.sizes)
        except WireError as exc:
            error = exc.reason
        decode_ms = (time.perf_counter_ns() - t0) / 1e6
        with self._lock:
            if self._closed:
                return
            self.received += 1
            if frame is None:
                self.rejected[error] = self.rejected.get(error, 0) + 1
                return
            if self.loss.dropped(frame.run, frame.seq):
                self.shim_dropped += 1
                return
            previous_run, previous_seq = self.filter.run, self.filter.last_seq
            reason = self.filter.accept(frame, time.monotonic_ns())
            if reason is not None:
                self.rejected[reason] = self.rejected.get(reason, 0) + 1
                return
            clock = self._clocks.get(frame.run)
            if frame.run != previous_run:
                self._run_since_s = recv_s
                if clock is None and self.on_new_run is not None:
                    self.on_new_run()
            clock_told = "" if clock is None else f"; {clock.describe()}"
            if previous_run is None:
                self.events.append(f"the operator's frames are arriving (run {frame.run:016x}){clock_told}")
            elif frame.run != previous_run:
                self.events.append(f"run {frame.run:016x} took over from {previous_run:016x}{clock_told}")
            self.accepted += 1
            if frame.run == previous_run:
                self._lost = None if self._lost is None else self._lost + frame.seq - previous_seq - 1
            else:
                self._lost = None  # a new run: what came before it is not known
            self._arrivals.append(recv_s)
            if self.log_seqs:
                self.accepted_ids.append((frame.run, frame.seq))
            shift = (clock.applied_ns if clock is not None
                     else 0 if recv_s - self._run_since_s >= CLOCK_WAIT_S else None)
            if shift is None:
                self.awaiting_clock += 1
                stages = {}
            else:
                self.latency_ms.add((recv_ns + shift - frame.t_ns) / 1e6)
                stages = frame_stages_ms(frame, recv_ns + shift)
                for stage, ms in stages.items():
                    self.stage_ms[stage].add(ms)
            self.stage_ms["decode"].add(decode_ms)
            if self._slot is not None:
                self.overwritten += 1
            self._slot = Received(frame, recv_ns, stages, self._lost, shift)

    def on_clock_reply(self, sent_ns: int, reply: Any) -> None:
        """The Zenoh callback of a clock query sent at `sent_ns` (`key_operator_clock`): the time first, then the
        payload."""
        received_ns = time.time_ns()
        sample = reply.ok
        if sample is not None:
            self.on_clock(sent_ns, sample.payload.to_bytes(), received_ns)

    def on_clock(self, sent_ns: int, data: bytes, received_ns: int | None = None) -> None:
        """One operator run's answer to a clock query sent at `sent_ns` and answered at `received_ns` (the robot's
        wall clock; now when not given). A run whose clock comes to differ from the robot's, or to agree with it again,
        is told in the events while it is the run the robot follows."""
        received_ns = time.time_ns() if received_ns is None else received_ns
        try:
            run, remote_ns = decode_clock(data)
        except WireError:
            with self._lock:
                self.clock_rejected += 1
            return
        with self._lock:
            if self._closed:
                return
            clock = self._clocks.pop(run, None) or ClockOffset()
            self._clocks[run] = clock  # the newest last
            while len(self._clocks) > CLOCK_RUNS:
                del self._clocks[next(iter(self._clocks))]
            before = clock.applied_ns
            if clock.add(sent_ns, remote_ns, received_ns) and run == self.filter.run \
                    and (before == 0) != (clock.applied_ns == 0):
                self.events.append(f"the operator's run {run:016x}: {clock.describe()}"
                                   + ("; its frames' latency and age are corrected for it" if before == 0 else ""))

    def clock_wanted(self) -> bool:
        """The followed run's clock is to be asked soon: not known while its frames' figures still wait for it
        (`CLOCK_WAIT_S`), or known from fewer than `CLOCK_SETTLE` exchanges."""
        with self._lock:
            run = self.filter.run
            if run is None:
                return False
            clock = self._clocks.get(run)
            if clock is None:
                return time.monotonic() - self._run_since_s < CLOCK_WAIT_S
            return clock.exchanges < CLOCK_SETTLE

    def followed(self) -> dict[str, Any]:
        """The operator run followed (hex, or None), its newest accepted seq (-1 before any) and the frames
        overwritten before a tick took them, for the state."""
        with self._lock:
            run = self.filter.run
            return {"run": None if run is None else f"{run:016x}", "last_seq": self.filter.last_seq,
                    "overwritten": self.overwritten}

    def clock_summary(self) -> dict[str, Any] | None:
        """How the followed run's clock stands against the robot's (`ClockOffset.summary`), or None when unknown."""
        with self._lock:
            clock = self._clocks.get(self.filter.run) if self.filter.run is not None else None
            return None if clock is None else clock.summary()

    def take_events(self) -> list[str]:
        """What happened on the link since the last call (a first run's frames, a run taking over), oldest first."""
        with self._lock:
            out, self.events = self.events, []
        return out

    def close(self) -> None:
        """Take no more frames: the session's figures are final from here, even while Zenoh still delivers."""
        with self._lock:
            self._closed = True

    def arrivals(self) -> np.ndarray:
        """The monotonic arrival times of the last `ARRIVALS` accepted frames [s], oldest first."""
        with self._lock:
            return np.fromiter(self._arrivals, dtype=float, count=len(self._arrivals))

    def take(self) -> Received | None:
        """The newest accepted frame since the last take, or None."""
        with self._lock:
            out, self._slot = self._slot, None
            if out is not None:
                self._lost = 0  # counted afresh from the frame taken
        return out


class ClockProbe:
    """Asks the operator's clock (`key_operator_clock`) every `every_s`, at once when a run with no known clock comes
    to be followed, and every `wanted_every_s` while that run's clock is wanted (`Receiver.clock_wanted`), on a
    thread of its own: a Zenoh
    query costs its caller 0.3-0.5 ms here (p99 1.7 ms), which the tick should not pay. `query(on_reply)` sends one
    query whose replies go to `on_reply`."""

    def __init__(self, receiver: Receiver, query: Callable[[Callable[[Any], None]], None], every_s: float = 2.0,
                 wanted_every_s: float = 0.1) -> None:
        self.receiver = receiver
        self.query = query
        self.every_s = every_s
        self.wanted_every_s = wanted_every_s
        self.failed = 0  # queries that raised (the session closing under it): the probe goes on
        self._wake = threading.Event()
        self._stopped = False
        receiver.on_new_run = self._wake.set
        self._thread = threading.Thread(target=self._run, name="clock-probe", daemon=True)

    def start(self) -> ClockProbe:
        """Start asking."""
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stopped:
            self._wake.clear()  # before the query: a new run told while it is out asks again at once
            try:
                self.query(self._replies_to(time.time_ns()))
            except Exception:  # a thread's edge: a failed query only leaves the clock as it was
                self.failed += 1
            self._wake.wait(self.wanted_every_s if self.receiver.clock_wanted() else self.every_s)

    def _replies_to(self, sent_ns: int) -> Callable[[Any], None]:
        """The reply callback of a query sent at `sent_ns`."""
        return lambda reply: self.receiver.on_clock_reply(sent_ns, reply)

    def close(self) -> None:
        """Stop asking (replies still in flight are taken until the receiver closes)."""
        self._stopped = True
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
