"""Checking incoming MAVLink 2 signatures: one gate for both programs, with replay protection.

:class:`Verifier` decides, per received frame (the raw bytes of one MAVLink packet):

* **signed** (MAVLink 2, ``incompat_flags`` bit 0, 13-byte trailer ``link_id``,
  48-bit ``timestamp``, 6-byte signature): the signature must be
  ``SHA-256(key + frame without the signature)[:6]`` (MAVLink "Message Signing").
  Then, per stream ``(sysid, compid, link_id)``, the timestamp must be *greater*
  than the last one accepted on that stream (else: ``REPLAYED``), and a stream
  seen for the first time must not be more than 60 s behind our own timestamp
  (else: ``STALE``; the same one-minute rule as the MAVLink specification and
  pymavlink). The stream's timestamp is recorded only *after* the signature
  checked out.
* **unsigned** (or MAVLink 1): ``UNSIGNED_ALLOWED`` when its message id is in the
  allow-list (default: RADIO_STATUS only, which a SiK radio injects unsigned;
  MAVProxy's default), else ``UNSIGNED``.

What pymavlink does and why this module exists: pymavlink's
``MAVLink.check_signature`` has the same rules but records a stream's
timestamp *before* it compares the signature, so one forged frame with a
far-future timestamp makes every genuine frame of that stream "old" (a
lock-out of the real sender); and its parser reports every refusal as one
``BAD_DATA("Invalid signature")``, so a receiver cannot count unsigned, wrongly
signed and replayed frames apart. Senders still use pymavlink's signing
(:func:`configure_sender`).

Left to the user (as in PX4): a process that restarts forgets its streams, so
a frame captured less than a minute before the restart is accepted once more
(the MAVLink rule for new streams); our own timestamp starts from the wall
clock (or a PX4 key file's stored one), so keep the clocks roughly right.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from geopid.mavlink.signing.keys import SigningKey, timestamp_now

# Frame layout (pymavlink's generated dialect: the MAVLink 2 protocol constants).
MAVLINK2_MAGIC: int = M.PROTOCOL_MARKER_V2
MAVLINK1_MAGIC: int = M.PROTOCOL_MARKER_V1
IFLAG_SIGNED: int = M.MAVLINK_IFLAG_SIGNED
SIGNATURE_LEN: int = M.MAVLINK_SIGNATURE_BLOCK_LEN  # link id (1) + timestamp (6) + signature (6)
HEADER_LEN: int = M.HEADER_LEN_V2
MSG_ID_RADIO_STATUS: int = M.MAVLINK_MSG_ID_RADIO_STATUS
NEW_STREAM_WINDOW = 60 * 100_000  # 60 s in 10 us units (MAVLink; pymavlink's 6000 * 1000)
DEFAULT_ALLOW_UNSIGNED = frozenset({MSG_ID_RADIO_STATUS})


class Verdict(enum.Enum):
    """What :meth:`Verifier.check` made of a frame."""

    ACCEPTED = "signed"
    UNSIGNED_ALLOWED = "unsigned, allowed"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"
    REPLAYED = "replayed"
    STALE = "replayed (stale timestamp)"

    @property
    def ok(self) -> bool:
        return self in (Verdict.ACCEPTED, Verdict.UNSIGNED_ALLOWED)


@dataclass
class SigningCounters:
    """Frames seen by one :class:`Verifier`, by verdict."""

    accepted: int = 0
    unsigned_allowed: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0  # REPLAYED and STALE

    @property
    def rejected(self) -> int:
        return self.unsigned + self.bad_signature + self.replayed

    def as_dict(self) -> dict[str, int]:
        return {
            "accepted": self.accepted,
            "unsigned_allowed": self.unsigned_allowed,
            "rejected": self.rejected,
            "unsigned": self.unsigned,
            "bad_signature": self.bad_signature,
            "replayed": self.replayed,
        }

    def describe(self) -> str:
        """``"3 rejected (2 unsigned, 1 bad signature, 0 replayed)"``."""
        return (
            f"{self.rejected} rejected ({self.unsigned} unsigned, {self.bad_signature} bad signature, "
            f"{self.replayed} replayed)"
        )


@dataclass(frozen=True)
class FrameInfo:
    """Header fields of a raw frame (enough to name it in a message)."""

    msg_id: int
    sysid: int
    compid: int
    signed: bool
    link_id: int = -1
    timestamp: int = -1


def frame_info(frame: bytes) -> FrameInfo | None:
    """Header of a MAVLink 1 or 2 frame; None if it is not one."""
    if len(frame) >= 8 and frame[0] == MAVLINK1_MAGIC:
        return FrameInfo(frame[5], frame[3], frame[4], False)
    if len(frame) < HEADER_LEN + 2 or frame[0] != MAVLINK2_MAGIC:
        return None
    msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    signed = bool(frame[2] & IFLAG_SIGNED) and len(frame) == HEADER_LEN + frame[1] + 2 + SIGNATURE_LEN
    if not signed:
        return FrameInfo(msg_id, frame[5], frame[6], False)
    trailer = frame[-SIGNATURE_LEN:]
    return FrameInfo(msg_id, frame[5], frame[6], True, trailer[0], int.from_bytes(trailer[1:7], "little"))


def signature_of(secret: bytes, frame_without_signature: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature of a frame (header .. link_id + timestamp)."""
    return hashlib.sha256(secret + frame_without_signature).digest()[:6]


class Verifier:
    """The receive-side signing gate (module docstring).

    Args:
        key: the shared key.
        allow_unsigned: message ids accepted without a signature.
        wall: Unix-time clock for our own timestamp (tests pass their own).
    """

    def __init__(
        self,
        key: SigningKey,
        allow_unsigned: Collection[int] = DEFAULT_ALLOW_UNSIGNED,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.key = key
        self.allow_unsigned = frozenset(int(i) for i in allow_unsigned)
        self.wall = wall
        self.counters = SigningCounters()
        self.streams: dict[tuple[int, int, int], int] = {}
        self._highest = key.timestamp  # the highest timestamp accepted (or PX4's stored one)
        self.last_rejected: tuple[Verdict, FrameInfo] | None = None

    def local_timestamp(self) -> int:
        """Our timestamp: the wall clock, or the highest timestamp accepted if that is later."""
        return max(timestamp_now(self.wall()), self._highest)

    def check(self, frame: bytes | bytearray) -> Verdict:
        """The verdict on one raw frame (module docstring); counted in :attr:`counters`."""
        verdict, info = self._check(bytes(frame))
        c = self.counters
        if verdict is Verdict.ACCEPTED:
            c.accepted += 1
        elif verdict is Verdict.UNSIGNED_ALLOWED:
            c.unsigned_allowed += 1
        else:
            if verdict is Verdict.UNSIGNED:
                c.unsigned += 1
            elif verdict is Verdict.BAD_SIGNATURE:
                c.bad_signature += 1
            else:
                c.replayed += 1
            if info is not None:
                self.last_rejected = (verdict, info)
        return verdict

    def _check(self, frame: bytes) -> tuple[Verdict, FrameInfo | None]:
        info = frame_info(frame)
        if info is None:
            return Verdict.UNSIGNED, None
        if not info.signed:
            return (Verdict.UNSIGNED_ALLOWED if info.msg_id in self.allow_unsigned else Verdict.UNSIGNED), info
        expected = signature_of(self.key.secret, frame[:-6])
        if not hmac.compare_digest(expected, frame[-6:]):
            return Verdict.BAD_SIGNATURE, info
        stream = (info.sysid, info.compid, info.link_id)
        last = self.streams.get(stream)
        if last is not None:
            if info.timestamp <= last:
                return Verdict.REPLAYED, info
        elif info.timestamp + NEW_STREAM_WINDOW < self.local_timestamp():
            return Verdict.STALE, info
        self.streams[stream] = info.timestamp
        self._highest = max(self._highest, info.timestamp)
        return Verdict.ACCEPTED, info


def configure_sender(mav: M.MAVLink, key: SigningKey, link_id: int, wall: float | None = None) -> None:
    """Make a pymavlink ``MAVLink`` object sign what it packs (``mav.signing``, as ``mavutil.setup_signing``).

    The initial timestamp is the wall clock (or a PX4 key file's, if later);
    pymavlink adds 1 per packet. Verification of what ``mav`` *parses* is left to
    a :class:`Verifier`: ``allow_unsigned_callback`` accepts everything so that
    pymavlink never drops a frame on its own (module docstring).
    """
    s = mav.signing
    s.secret_key = key.secret
    s.link_id = int(link_id) & 0xFF
    s.timestamp = max(timestamp_now(wall), key.timestamp + 1)
    s.sign_outgoing = True
    s.allow_unsigned_callback = lambda _mav, _msg_id: True


def refresh_timestamp(mav: M.MAVLink, wall: float | None = None) -> None:
    """Move a sender's signing timestamp up to the wall clock (call before packing).

    pymavlink only adds 1 per packet, so a long-running sender that sends little
    falls behind real time; once more than a minute behind, a receiver that
    (re)starts takes its stream for a stale replay and refuses it for good.
    """
    s = mav.signing
    now = timestamp_now(wall)
    if now > s.timestamp:
        s.timestamp = now


class RateLimit:
    """True at most once per ``period`` (s) of the clock passed to :meth:`ready`."""

    def __init__(self, period: float) -> None:
        self.period = float(period)
        self._last = -float("inf")

    def ready(self, now: float) -> bool:
        if now - self._last >= self.period:
            self._last = now
            return True
        return False
