"""Freshness by the board's own clock: a framed sensor frame new by its sequence number may
steer the controller only if its board time advances and lies within a window of the host's
clock.

A sequence number says a frame is new to this host, not that it is new: a frame held back (a
buffer released after a stall, a pty's backlog) or replayed carries an old board time. The
clock keeps the offset host time - board time along the fastest path seen (the frames' lower
envelope); a frame is fresh when its board time is not before the last fresh one's (the same
millisecond is no step back: frames at 1 kHz share some) and its lateness against that
envelope is within `window_s`. The envelope follows a board clock that runs slower than the
host's by at most `DRIFT_FRACTION` (an Uno's ceramic resonator is within 0.5 %) and drops at
once to a frame that came faster. Nothing a refused frame carries moves it, so a stale or
replayed window costs only the frames inside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DRIFT_FRACTION = 0.01  # the board's clock may run this much slower than the host's
TIME_MODULUS_MS = 1 << 32  # the frame's u32 board time in ms wraps (after 49.7 days)


@dataclass
class BoardClock:
    """The board-time check of one sensor stream; `reset()` when a handshake starts a new count
    (the board may have restarted its clock): the next frame anchors it again."""

    window_s: float
    offset_s: float = math.nan  # host time - board time on the fastest path; NaN: not anchored
    board_s: float = 0.0  # the last fresh frame's board time (unwrapped)
    last_ms: int = 0
    host_s: float = 0.0  # when the last fresh frame was read
    behind: int = 0  # frames whose board time went back
    outside: int = 0  # frames later (or earlier) than the window allows

    def reset(self) -> None:
        self.offset_s = math.nan

    def fresh(self, time_ms: int, host_s: float) -> bool:
        """Whether a frame with board time `time_ms` read at host time `host_s` is fresh;
        a fresh one moves the clock on, a refused one is counted and changes nothing."""
        if math.isnan(self.offset_s):
            self.board_s, self.offset_s = time_ms * 1e-3, host_s - time_ms * 1e-3
            self.last_ms, self.host_s = time_ms, host_s
            return True
        step_ms = (time_ms - self.last_ms) % TIME_MODULUS_MS
        if step_ms >= TIME_MODULUS_MS // 2:  # the same ms is no step back (frames at >= 1 kHz)
            self.behind += 1
            return False
        board_s = self.board_s + step_ms * 1e-3
        allowance_s = DRIFT_FRACTION * max(host_s - self.host_s, 0.0)
        lateness_s = host_s - board_s - self.offset_s
        if not -self.window_s <= lateness_s <= self.window_s + allowance_s:
            self.outside += 1
            return False
        self.offset_s += min(lateness_s, allowance_s)  # down to a faster path, up by the drift
        self.board_s, self.last_ms, self.host_s = board_s, time_ms, host_s
        return True
