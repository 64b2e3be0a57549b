"""The robot's receive path: the Zenoh callback validates each payload, applies the loss shim, filters by run and
seq, and keeps only the newest frame for the next tick."""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.loss import LossModel
from shared.metrics import Window
from shared.wire import SeqFilter, StyleFrame, WireError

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


@dataclass
class Received:
    """A frame that passed validation, with when it arrived."""

    frame: StyleFrame
    recv_ns: int
    stages_ms: dict[str, float]  # its stages so far (`frame_stages_ms`)
    lost: int | None = None  # frames of its run that never arrived since the last one taken (None: a new run)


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
            if previous_run is None:
                self.events.append(f"the operator's frames are arriving (run {frame.run:016x})")
            elif frame.run != previous_run:
                self.events.append(f"run {frame.run:016x} took over from {previous_run:016x}")
            self.accepted += 1
            if frame.run == previous_run:
                self._lost = None if self._lost is None else self._lost + frame.seq - previous_seq - 1
            else:
                self._lost = None  # a new run: what came before it is not known
            self._arrivals.append(recv_s)
            if self.log_seqs:
                self.accepted_ids.append((frame.run, frame.seq))
            self.latency_ms.add((recv_ns - frame.t_ns) / 1e6)
            stages = frame_stages_ms(frame, recv_ns)
            for stage, ms in stages.items():
                self.stage_ms[stage].add(ms)
            self.stage_ms["decode"].add(decode_ms)
            if self._slot is not None:
                self.overwritten += 1
            self._slot = Received(frame, recv_ns, stages, self._lost)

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
