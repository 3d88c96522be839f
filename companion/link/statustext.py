"""STATUSTEXT: chunks joined into texts, texts sanitised, and the rate they are shown at (C14, C8).

MAVLink 2 chunks a text longer than 50 characters (common.xml STATUSTEXT ``id`` /
``chunk_seq``; PX4 ``src/modules/mavlink/streams/STATUSTEXT.hpp`` sends its long
``mavlink_log`` texts that way): chunks of one ``id`` are joined (a chunk shorter than
50 characters is the last), at most :data:`STATUSTEXT_MAX_PENDING` texts at a time and
:data:`STATUSTEXT_MAX_CHUNKS` chunks each; an incomplete one is handed on after
:data:`STATUSTEXT_FLUSH_S` marked ``[incomplete]``. Every text is sanitised
(:func:`sanitize_text`: control and format characters escaped, bounded length) before
anyone prints it, and the flight and the daemon print them through
:func:`text_rate_limit` (:data:`TEXT_RATE_HZ` lines a second in bursts of :data:`TEXT_BURST`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from companion import console

STATUSTEXT_LEN = 50  # characters in one chunk (common.xml STATUSTEXT.text: char[50])
STATUSTEXT_FLUSH_S = 1.0  # an incomplete chunked text is handed on after this long (s, wall)
STATUSTEXT_MAX_PENDING = 8
STATUSTEXT_MAX_CHUNKS = 20  # 1000 characters
TEXT_MAX_CHARS = 1000

TEXT_RATE_HZ = 5.0  # vehicle STATUSTEXT lines shown per second
TEXT_BURST = 20


def text_rate_limit() -> console.RateLimit:
    """The limit vehicle texts are printed through (:data:`TEXT_RATE_HZ`, bursts of :data:`TEXT_BURST`)."""
    return console.RateLimit(TEXT_RATE_HZ, TEXT_BURST)


def sanitize_text(text: str, limit: int = TEXT_MAX_CHARS) -> str:
    """``text`` safe to print: control and format characters escaped (``\\x1b``), at most ``limit`` characters.

    A vehicle's (or a spoofer's) STATUSTEXT must not drive the user's terminal
    (escape sequences, carriage returns, bidirectional overrides).
    """
    out = []
    for ch in text[: limit + 1]:
        if ch.isprintable():
            out.append(ch)
        else:
            o = ord(ch)
            out.append(f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}")
    clean = "".join(out)
    return clean if len(text) <= limit else clean[:limit] + "..."


@dataclass
class _PendingText:
    """A chunked STATUSTEXT being joined: severity, when its first chunk came (monotonic s), chunks by seq."""

    severity: int
    since: float
    parts: dict[int, str] = field(default_factory=dict)
    last: int | None = None


class TextAssembler:
    """Joins STATUSTEXT chunks (module docstring) and hands on whole, sanitised texts.

    Args:
        emit: called with ``(severity, text, now)`` for every text, sanitised.
        reject: called with a reason for a chunk refused (counted as rejected input).
    """

    def __init__(self, emit: Callable[[int, str, float], None], reject: Callable[[str], None]) -> None:
        self._emit = emit
        self._reject = reject
        # chunked texts being joined, by (sysid, compid, id)
        self.pending: dict[tuple[int, int, int], _PendingText] = {}

    def add(self, msg: Any, src_sys: int, src_comp: int, now: float) -> None:
        """One STATUSTEXT (chunk): hand the text on, or join it with its other chunks."""
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
        text = text.split("\x00", 1)[0]
        text_id = int(getattr(msg, "id", 0) or 0)
        if text_id == 0:  # common.xml: "the only chunk in the sequence ... emitted immediately"
            self._hand_on(msg.severity, text, now)
            return
        seq = int(getattr(msg, "chunk_seq", 0) or 0)
        if seq >= STATUSTEXT_MAX_CHUNKS:
            self._reject("statustext chunks beyond the limit")
            return
        key = (src_sys, src_comp, text_id)
        p = self.pending.get(key)
        if p is not None and seq in p.parts:  # the id came round again: a new text
            self._flush(key, now)
            p = None
        if p is None:
            if len(self.pending) >= STATUSTEXT_MAX_PENDING:
                self._flush(min(self.pending, key=lambda k: self.pending[k].since), now)
            p = self.pending[key] = _PendingText(msg.severity, now)
        p.parts[seq] = text
        # common.xml: a null in the text marks the last chunk (pymavlink cuts there, one character per byte)
        if len(text) < STATUSTEXT_LEN:
            p.last = seq if p.last is None else min(p.last, seq)
        if p.last is not None and all(k in p.parts for k in range(p.last + 1)):
            del self.pending[key]
            self._hand_on(p.severity, "".join(p.parts[k] for k in range(p.last + 1)), now)

    def flush_stale(self, now: float) -> None:
        """Hand on, marked ``[incomplete]``, every text whose first chunk is older than STATUSTEXT_FLUSH_S."""
        for key in [k for k, p in self.pending.items() if now - p.since > STATUSTEXT_FLUSH_S]:
            self._flush(key, now)

    def _flush(self, key: tuple[int, int, int], now: float) -> None:
        p = self.pending.pop(key)
        joined = "".join(p.parts.get(k, "...") for k in range(max(p.parts) + 1))
        self._hand_on(p.severity, joined + " [incomplete]", now)

    def _hand_on(self, severity: int, text: str, now: float) -> None:
        self._emit(int(severity), sanitize_text(text), now)
