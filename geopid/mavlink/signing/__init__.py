"""MAVLink 2 message signing shared by ``sim_bridge`` and ``companion`` (which never import each other).

* :mod:`geopid.mavlink.signing.keys`: the key file format (64 hex digits, or PX4's 40-byte
  ``mavlink-signing-key.bin``), its validation, passphrases (SHA-256, as MAVProxy
  and QGroundControl), signing timestamps;
* :mod:`geopid.mavlink.signing.verify`: the receive-side gate (signature, per-stream
  timestamp replay protection, unsigned allow-list, counters) and the pymavlink
  sender set-up.

``python -m geopid.mavlink.signing keygen PATH [--passphrase TEXT]`` writes a key file.
Imports only the standard library.
"""

from geopid.mavlink.signing.keys import (
    FORMAT_HELP,
    KeyFileError,
    SigningKey,
    key_from_passphrase,
    load_key,
    parse_key,
    random_key,
    timestamp_now,
    write_key,
)
from geopid.mavlink.signing.verify import (
    DEFAULT_ALLOW_UNSIGNED,
    FrameInfo,
    RateLimit,
    SigningCounters,
    Verdict,
    Verifier,
    configure_sender,
    frame_info,
    refresh_timestamp,
    signature_of,
)

__all__ = [
    "DEFAULT_ALLOW_UNSIGNED",
    "FORMAT_HELP",
    "FrameInfo",
    "KeyFileError",
    "RateLimit",
    "SigningCounters",
    "SigningKey",
    "Verdict",
    "Verifier",
    "configure_sender",
    "frame_info",
    "key_from_passphrase",
    "load_key",
    "parse_key",
    "random_key",
    "refresh_timestamp",
    "signature_of",
    "timestamp_now",
    "write_key",
]
