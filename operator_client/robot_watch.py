"""What the robot says back: its state on `plbm/<session>/robot/state` (5 times a second), read by the operator so
its status line can say whether the robot gets its frames and what it does with them."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, TypeGuard

from shared.wire import WireError, decode_state

SILENT_S = 3.0  # no state from the robot for this long: the line says so (it publishes 5 times a second)


@dataclass(frozen=True)
class RobotState:
    """The fields of a robot's state the operator reads, checked."""

    run: str | None  # the operator run it follows (hex)
    last_seq: int  # the newest seq it accepted of that run
    accepted: int  # frames it accepted in all
    ticks: dict[str, int]  # its ticks by source, in all
    source: str  # this tick's source
    overwritten: int = 0  # frames it took too late for any tick (a newer one came first), in all

    @classmethod
    def parse(cls, data: bytes) -> RobotState:
        """From the state's bytes; `WireError` when they are not a robot's state (an older robot's state, without
        `run` and `last_seq`, gives run None)."""
        d = decode_state(data)
        ticks, source, accepted = d.get("ticks"), d.get("source"), d.get("accepted")
        run, last_seq, overwritten = d.get("run"), d.get("last_seq", -1), d.get("overwritten", 0)
        if not (isinstance(ticks, dict) and all(isinstance(k, str) and _count(v) for k, v in ticks.items())
                and isinstance(source, str) and _count(accepted) and (run is None or isinstance(run, str))
                and isinstance(last_seq, int) and not isinstance(last_seq, bool) and _count(overwritten)):
            raise WireError("bad_type", "a robot's state has ticks, source, accepted, run and last_seq")
        return cls(run, last_seq, accepted, dict(ticks), source, overwritten)


def _count(v: Any) -> TypeGuard[int]:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


class RobotWatch:
    """The robot's newest state (set on Zenoh's thread) against the one the last status line told of."""

    def __init__(self, run: int, silent_s: float = SILENT_S) -> None:
        self.run = f"{run:016x}"
        self.silent_s = silent_s
        self._lock = threading.Lock()
        self._latest: RobotState | None = None
        self._latest_s = 0.0
        self._told: RobotState | None = None
        self.states = 0  # states heard
        self.rejected = 0  # messages on the key that were no robot's state
        self._first_own: RobotState | None = None  # the first and newest states that followed this run
        self._last_own: RobotState | None = None

    def on_sample(self, sample: Any) -> None:
        """The Zenoh callback."""
        self.on_bytes(sample.payload.to_bytes(), time.monotonic())

    def on_bytes(self, data: bytes, now_s: float) -> None:
        """One state that arrived at `now_s` (monotonic)."""
        try:
            state = RobotState.parse(data)
        except WireError:
            with self._lock:
                self.rejected += 1
            return
        with self._lock:
            self.states += 1
            self._latest, self._latest_s = state, now_s
            if state.run == self.run:
                restarted = self._last_own is not None and state.accepted < self._last_own.accepted
                self._first_own = state if self._first_own is None or restarted else self._first_own  # a robot
                # that restarted counts afresh: the share is of the frames since
                self._last_own = state

    def line(self, now_s: float) -> str | None:
        """What the robot did since the last line, for the status line; None before it has said anything."""
        parts = self.parts(now_s)
        return None if parts is None else "; ".join(parts)

    def parts(self, now_s: float) -> list[str] | None:
        """`line`'s clauses, each whole (the page shows one a row); None before the robot has said anything."""
        with self._lock:
            latest, age_s = self._latest, now_s - self._latest_s
            told = self._told or self._first_own  # the first line: since the robot first followed this run
            self._told = latest
        if latest is None:
            return None
        if age_s > self.silent_s:
            return [f"no word from the robot for {age_s:.0f} s"]
        if latest.run is not None and latest.run != self.run:
            return [f"the robot follows another operator's run ({latest.run}), not this one ({self.run})"]
        parts = []
        if (told is not None and told.run == latest.run == self.run and latest.last_seq > told.last_seq
                and latest.accepted >= told.accepted):  # not across a restart of the robot
            sent = latest.last_seq - told.last_seq
            took = min(sent, latest.accepted - told.accepted)
            late = latest.overwritten - told.overwritten
            parts.append(f"the robot took {took} of the {sent} frames sent since the last line "
                         f"({100 * took / sent:.0f}%)" + (f", {late} of them too late to be used" if late > 0 else ""))
        if told is not None and all(latest.ticks.get(k, 0) >= v for k, v in told.ticks.items()):
            ticks = {k: v - told.ticks.get(k, 0) for k, v in latest.ticks.items()}
            total = sum(ticks.values())
            if total:
                parts.append("its ticks " + ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in ticks.items() if v))
        parts.append(f"now {latest.source}")
        return parts

    def summary(self) -> dict[str, Any]:
        """For the exit summary: the states heard, and the share of this run's frames the robot took."""
        with self._lock:
            first, last = self._first_own, self._last_own
            out: dict[str, Any] = {"states": self.states, "rejected": self.rejected}
            if first is not None and last is not None and last.last_seq > first.last_seq:
                sent = last.last_seq - first.last_seq
                out["frames_taken_frac"] = round(min(1.0, (last.accepted - first.accepted) / sent), 4)
            return out
