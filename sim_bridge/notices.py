"""How often the vehicle may say the same kind of thing: one rate limiter for its STATUSTEXTs.

A client that sends a stream of bad input (a fuzzer, a companion with a bug) must
not make the vehicle flood both links with one STATUSTEXT per refused message
(measured: about 325 a second per link under the fuzz, docs/reliability.md S3).
PX4 itself has no such limit in ``mavlink_log``; its events interface drops by
queue size. Ours: at most ``burst`` texts per ``period``; a text let through
after some were held back says how many (:meth:`NoticeLimiter.annotate`).

The clock is the caller's: the vehicle logic uses simulated time (rejected
set-points, :mod:`sim_bridge.vehicle`), the endpoint the wall clock (refused
commands and parameters, which also come while lockstep time stands still).
"""

from __future__ import annotations

import math


class NoticeLimiter:
    """At most ``burst`` notices per ``period`` of the caller's clock (s).

    Args:
        period: length of one window (s), > 0.
        burst: notices let through per window, >= 1.
    """

    def __init__(self, period: float, burst: int = 1) -> None:
        if not (period > 0.0 and math.isfinite(period)):
            raise ValueError(f"notice period must be > 0 s, got {period!r}")
        if burst < 1:
            raise ValueError(f"notice burst must be >= 1, got {burst!r}")
        self.period = float(period)
        self.burst = int(burst)
        self.suppressed = 0  # held back since the last one let through
        self.suppressed_total = 0
        self._window_start = -math.inf
        self._in_window = 0

    def admit(self, now: float) -> int | None:
        """Let one notice through at ``now``? None: hold it back (counted); else the number
        held back since the last one let through (and that count starts again at 0)."""
        if now - self._window_start >= self.period:
            self._window_start = now
            self._in_window = 0
        if self._in_window >= self.burst:
            self.suppressed += 1
            self.suppressed_total += 1
            return None
        self._in_window += 1
        held, self.suppressed = self.suppressed, 0
        return held

    def annotate(self, text: str, now: float) -> str | None:
        """``text`` if it may go out now, with ``" (+N suppressed)"`` when N were held back; else None."""
        held = self.admit(now)
        if held is None:
            return None
        return f"{text} (+{held} suppressed)" if held else text
