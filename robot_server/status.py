"""What the robot's log says of the session as it runs: the status line's notes, the operator's silence, and the
ticks by source in words (the exit summary's line and the demo's)."""

from __future__ import annotations

from typing import Any


class Silence:
    """Says when the operator's frames have stopped for the watchdog's rest time (the arms go to rest) and when they
    come back, for the robot's log: the status line every 5 s shows the source, not since when."""

    def __init__(self, rest_s: float) -> None:
        self.rest_s = rest_s
        self.last_frame_s: float | None = None
        self.silent = False

    def update(self, now_s: float, got_frame: bool) -> str | None:
        """This tick's line, if any: the rest reached, or the frames back after it."""
        if got_frame:
            line = None
            if self.silent and self.last_frame_s is not None:
                line = f"the operator's frames are back after {now_s - self.last_frame_s:.1f} s"
            self.silent, self.last_frame_s = False, now_s
            return line
        if self.last_frame_s is None or self.silent or now_s - self.last_frame_s < self.rest_s:
            return None
        self.silent = True
        return f"no frame from the operator for {self.rest_s:g} s: the arms rest until frames come back"


BURST_SHARE = 0.05  # frames overwritten before their tick, of those accepted since the last status line, that the
# line tells of: a few are usual (a frame just after its tick's phase); more is frames coming in bursts


def unseen_note(not_learned: int, recalled_away: int = 0) -> str:
    """The status line's word on fresh frames the associator did not learn from since the last line, and on those
    whose gesture it recalled since (both of the operator's arms out of their camera)."""
    return ((f"; {not_learned} frames not learned from (an arm out of the operator's camera, sent at rest)"
             if not_learned > 0 else "")
            + (f"; {recalled_away} frames' gesture recalled (both of the operator's arms out of their camera)"
               if recalled_away > 0 else ""))


def burst_note(overwritten: int, accepted: int) -> str:
    """The status line's word on frames that came in bursts since the last line (empty when few did): a link that
    retransmits lost packets (Zenoh's TCP) holds frames back and lets them go together, and a tick uses the newest."""
    if accepted <= 0 or overwritten < BURST_SHARE * accepted:
        return ""
    return (f"; {overwritten} of the {accepted} frames came in bursts, the older unused (a link losing packets? "
            "docs/deployment.md)")


def status_timing(slowest_ms: float, latest_ms: float, period_s: float) -> str:
    """The status line's timing: the slowest tick and the latest wake-up since the last line, and a plain word when
    the ticks fell behind the rate by more than a period (a machine whose cores other work keeps busy: a frame then
    waits too, docs/deployment.md)."""
    text = f"slowest tick {slowest_ms:.1f} ms, latest wake-up {latest_ms:.1f} ms"
    if latest_ms > 1e3 * period_s:
        text += " (behind the tick rate: the machine's cores are busy)"
    return text


def ticks_line(s: dict[str, Any]) -> str:
    """The summary's ticks by source, for a person: "fresh 310 (43%), last 110 (15%), ..."; above the frames' rate
    the ticks between two frames are said, so a 60 Hz robot's "last" is not read as lost frames."""
    t, between = s["ticks"], s.get("ticks_between_frames", 0)
    total = max(sum(t.values()), 1)
    return ", ".join(f"{k} {v} ({100 * v / total:.0f}%" + (f"; {between} of them between two frames" if
                                                            k == "last" and between else "") + ")"
                     for k, v in t.items())
