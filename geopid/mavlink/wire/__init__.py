"""MAVLink 2 wire helpers both programs share (the companion and the bundled vehicle).

Like :mod:`geopid.mavlink.signing`, this package knows only the MAVLink 2 frame and pymavlink's
message classes; it imports neither ``companion`` nor ``sim_bridge``
(docs/ARCHITECTURE.md section 1).

* :class:`FastDecoder` / :func:`decode_frame`: one hot message type decoded from a
  raw MAVLink 2 frame with one precompiled ``struct``, CRC (with CRC_EXTRA)
  checked, giving the same message object pymavlink's generic parser builds.
"""

from geopid.mavlink.wire.fast_decode import (
    AVAILABLE,
    HEADER_LEN,
    MAGIC_V2,
    SIGNATURE_LEN,
    FastDecoder,
    decode_frame,
    decoders_for,
    frame_msg_id,
)

__all__ = [
    "AVAILABLE",
    "HEADER_LEN",
    "MAGIC_V2",
    "SIGNATURE_LEN",
    "FastDecoder",
    "decode_frame",
    "decoders_for",
    "frame_msg_id",
]
