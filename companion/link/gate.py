"""What may reach the dispatch: the signing gate, and whose frames count as the vehicle's.

Signing (``signing=`` a :class:`geopid.mavlink.signing.SigningKey`, CLI ``--signing-key``): the
sender signs everything (:mod:`companion.link.send`) and :class:`SigningGate` passes on only what
:class:`geopid.mavlink.signing.Verifier` accepts from the vehicle: correctly signed, newer than the
last frame of its stream, or unsigned RADIO_STATUS. Everything else is counted
(:attr:`SigningGate.counters`) and dropped before it can touch the vehicle state, the ACKs or the
STATUSTEXTs. A correctly signed frame makes its sender trusted (the transport may then send it our
HEARTBEAT: nobody without the key can make us send to them). Without a key, a vehicle that signs is
noticed (:attr:`SigningGate.signed_frames_seen`) so that a silent vehicle can be explained
(:meth:`SigningGate.hint`).

Sources (docs/ARCHITECTURE.md section 4, issue 9 C6, C9): the vehicle is the first system whose
HEARTBEAT names an autopilot (``autopilot != MAV_AUTOPILOT_INVALID``); afterwards only frames of its
system id are read (:func:`source_of`), and only frames of its autopilot component keep it alive and
may carry its state.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as M

from companion.link.common import VehicleStatus
from geopid.mavlink.signing import SigningCounters, SigningKey, Verdict, Verifier, frame_info


class Source(enum.Enum):
    """Who sent a frame, as far as the link is concerned."""

    STRANGER = "another system (or no vehicle yet)"
    VEHICLE_SYSTEM = "another component of the vehicle"
    AUTOPILOT = "the vehicle's autopilot"


def source_of(vehicle: VehicleStatus | None, src_sys: int, src_comp: int) -> Source:
    """Whose frame (``src_sys``, ``src_comp``) is, given the vehicle found so far (module docstring)."""
    if vehicle is None or src_sys != vehicle.sysid:
        return Source.STRANGER
    return Source.AUTOPILOT if src_comp == vehicle.compid else Source.VEHICLE_SYSTEM


def names_an_autopilot(heartbeat: Any) -> bool:
    """A HEARTBEAT from an autopilot (not a GCS, another companion, a camera ...)."""
    return bool(heartbeat.autopilot != M.MAV_AUTOPILOT_INVALID)


def _nothing() -> None:
    return None


class SigningGate:
    """The receive side of signing (module docstring).

    Args:
        key: the shared key, or None (signing off: everything passes, signed vehicles are noticed).

    Attributes:
        on_verified: called for every correctly signed frame (its sender may be trusted: the link
            sets the transport's ``trust_source`` when it opens).
    """

    def __init__(self, key: SigningKey | None) -> None:
        self.key = key
        self.verifier: Verifier | None = None if key is None else Verifier(key)
        self.signed_frames_seen = 0
        self.on_verified: Callable[[], None] = _nothing

    @property
    def counters(self) -> SigningCounters | None:
        """Frames from the vehicle by signing verdict (None when signing is off)."""
        return None if self.verifier is None else self.verifier.counters

    def admit(self, msg: Any) -> bool:
        """True: ``msg`` may be dispatched."""
        verifier = self.verifier
        if verifier is None:
            if self.signed_frames_seen == 0 and msg.get_type() == "HEARTBEAT":  # 1 Hz: no cost
                info = frame_info(bytes(msg.get_msgbuf()))
                if info is not None and info.signed:
                    self.signed_frames_seen += 1
            return True
        verdict = verifier.check(msg.get_msgbuf())
        if verdict is Verdict.ACCEPTED:
            self.on_verified()
        return verdict.ok

    def hint(self, url: object) -> str:
        """Why a vehicle may not answer, as far as signing can explain it ("" if it cannot)."""
        c = self.counters
        if c is not None and c.rejected and c.accepted == 0:
            return (
                f" (signing: {c.describe()} from {url}; is the vehicle using the same "
                "--signing-key, or any key at all?)"
            )
        if c is None and self.signed_frames_seen:
            return " (the vehicle signs its messages: give the companion its --signing-key)"
        return ""
