"""Rejected input, counted by reason, and the one warning line a second that says so (issue 9, C8, C9).

Reasons: ``"malformed packets"`` (bad CRC, length, truncated: :attr:`Rejections.bad_packets`),
``"signing"`` (the signing gate's refusals, :class:`geopid.mavlink.signing.SigningCounters`),
and the ones the dispatch and the STATUSTEXT assembly name (``"state from another component"``,
``"state in unknown frames"``, ``"state stamp jump"``, ``"unusable ODOMETRY"``,
``"statustext chunks beyond the limit"`` ...).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable

from companion import console
from geopid.mavlink.signing import SigningCounters

REJECT_REPORT_S = 1.0  # at most one "rejected input" line this often (s)


class Rejections:
    """Counts of rejected input since the link opened (one per link).

    Args:
        source: what the input came from, for the warning line (the link's URL).
        signing: the signing gate's counters, or a callable giving None when signing is off.
    """

    def __init__(self, source: object, signing: Callable[[], SigningCounters | None]) -> None:
        self.source = source
        self.bad_packets = 0
        self._signing = signing
        self._by_reason: collections.Counter[str] = collections.Counter()
        self._reported: dict[str, int] = {}
        self._reported_total = 0
        self._report_at = -math.inf

    def reject(self, reason: str) -> None:
        self._by_reason[reason] += 1

    def counts(self) -> dict[str, int]:
        """Rejected input by reason; reasons with 0 left out."""
        out = {"malformed packets": self.bad_packets, **self._by_reason}
        c = self._signing()
        if c is not None:
            out["signing"] = c.rejected
        return {k: int(v) for k, v in out.items() if v}

    def maybe_report(self, now: float) -> None:
        """One warning line with what was rejected since the last one (at most every REJECT_REPORT_S)."""
        if now - self._report_at < REJECT_REPORT_S:
            return
        # Called on every pump: the counts only grow, so an unchanged total means nothing new to
        # report, without building the per-reason dictionaries (once per lockstep tick otherwise).
        c = self._signing()
        total = self.bad_packets + sum(self._by_reason.values()) + (c.rejected if c is not None else 0)
        if total == self._reported_total:
            return
        counts = self.counts()
        new = {k: v - self._reported.get(k, 0) for k, v in counts.items() if v > self._reported.get(k, 0)}
        if not new:
            return
        self._reported = counts
        self._reported_total = total
        self._report_at = now
        what = ", ".join(f"{n} {k}" for k, n in sorted(new.items()))
        console.warn(
            f"rejected input from {self.source}: {sum(new.values())} since the last report ({what}); "
            f"{sum(counts.values())} in all"
        )
