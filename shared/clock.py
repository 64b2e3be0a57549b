"""The offset between two processes' clocks, from exchanges of a query and its reply (NTP's clock filter, in small).

The operator stamps its frames with its own wall clock and the robot measures their latency on its own, so across two
machines every such figure holds the offset between the two clocks: an operator whose clock runs 2 s ahead shows a
latency of -2 s. The robot asks the operator for its time now and then (a Zenoh query, `key_operator_clock`) and
corrects those figures by what the exchanges show.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

QUERY_TIMEOUT_S = 1.0  # a reply later than this is not waited for: its round trip would bound little
KEEP_EXCHANGES = 16  # the exchanges an estimate is taken from (32 s at one every 2 s: clocks drift a few
# hundredths of a millisecond a second, so the window stays short)


@dataclass(frozen=True)
class Exchange:
    """One query and its reply: sent and received on the local clock, answered on the remote one [ns]."""

    sent_ns: int
    remote_ns: int
    received_ns: int

    @property
    def offset_ns(self) -> float:
        """The remote clock minus the local one, taking the answer to lie halfway through the round trip."""
        return self.remote_ns - (self.sent_ns + self.received_ns) / 2

    @property
    def delay_ns(self) -> int:
        """The round trip [ns]: the offset is within half of it of `offset_ns`, whichever way the time was spent."""
        return self.received_ns - self.sent_ns


class ClockOffset:
    """The remote clock minus this one, from the last `keep` exchanges.

    The exchange with the shortest round trip bounds the offset best: the remote took its time somewhere between the
    query and the reply, so the true offset lies within half that round trip of the exchange's midpoint estimate.
    `applied_ns` is what figures spanning the two clocks are corrected by: that estimate once the exchanges prove the
    clocks differ (the bound excludes zero), and 0 while they do not. Two processes on one machine, or clocks kept in
    step by NTP, agree better than a round trip can show, and a correction within the bound would only add its noise.
    """

    def __init__(self, keep: int = KEEP_EXCHANGES) -> None:
        self._kept: deque[Exchange] = deque(maxlen=keep)
        self.exchanges = 0  # taken in all
        self.best: Exchange | None = None  # the kept exchange with the shortest round trip, or None before the first
        self.applied_ns = 0  # the correction in force [ns]: add it to a local time to have the remote clock's

    def add(self, sent_ns: int, remote_ns: int, received_ns: int) -> bool:
        """One exchange; False (and nothing kept) when its reply came before its query (a local clock stepped)."""
        if received_ns < sent_ns:
            return False
        self._kept.append(Exchange(sent_ns, remote_ns, received_ns))
        self.exchanges += 1
        best = self.best = min(self._kept, key=lambda e: e.delay_ns)  # kept up to date here: every frame reads it
        self.applied_ns = 0 if abs(best.offset_ns) <= best.delay_ns / 2 else round(best.offset_ns)
        return True

    def summary(self) -> dict[str, Any]:
        """For an exit summary: the estimate, its bound and the correction applied [ms], and the exchanges taken."""
        best = self.best
        return {"offset_ms": None if best is None else round(best.offset_ns / 1e6, 3),
                "bound_ms": None if best is None else round(best.delay_ns / 2e6, 3),
                "applied_ms": round(self.applied_ns / 1e6, 3), "exchanges": self.exchanges}

    def describe(self) -> str:
        """One line for a log: how the remote clock stands against this one."""
        best = self.best
        if best is None:
            return "no exchange of the clocks yet"
        bound = f"within {best.delay_ns / 2e6:.1f} ms"
        if self.applied_ns == 0:
            return f"the clocks agree {bound}"
        ahead = "ahead of" if best.offset_ns > 0 else "behind"
        return f"its clock is {abs(best.offset_ns) / 1e6:.1f} ms {ahead} this one ({bound})"
