"""MAVLink 2 signing keys: the key file, its validation, passphrases, signing timestamps.

Key file (``--signing-key PATH`` of ``sim-bridge`` and ``companion``), one of:

* **hex text** (our format): 64 hexadecimal digits = the 32-byte secret key, on
  one line; blank lines and lines starting with ``#`` are ignored, case and
  surrounding whitespace do not matter. ``python -m geopid.mavlink.signing keygen PATH`` writes
  one, random or from a passphrase.
* **PX4's key file** ``/mavlink/mavlink-signing-key.bin`` (PX4 ``MavlinkSignControl``,
  docs.px4.io "MAVLink Message Signing"): exactly 40 bytes of binary, the 32-byte
  key then a ``uint64`` little-endian signing timestamp (10 us units since
  2015-01-01). The timestamp is used as a lower bound of ours.

Anything else is refused with a message naming the file and these two formats.
The all-zero key is refused too (in ``SETUP_SIGNING`` it means "signing off").

Passphrases: MAVProxy (``signing setup PASSPHRASE``) and QGroundControl derive
the key as ``SHA-256(passphrase)`` (UTF-8): :func:`key_from_passphrase` does the
same, so a key file made with ``keygen --passphrase`` matches a GCS that was
given the same passphrase.

Signing timestamps (MAVLink "Message Signing"): 48-bit, 10 us units since
2015-01-01 00:00 UTC (Unix time 1420070400), as pymavlink's ``setup_signing``.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
import string
import time
from dataclasses import dataclass, field
from pathlib import Path

KEY_LEN = 32
PX4_FILE_LEN = 40
EPOCH_2015 = 1420070400  # Unix time of 2015-01-01 00:00 UTC
TIMESTAMP_UNITS_PER_S = 100_000  # 10 us
TIMESTAMP_MAX = (1 << 48) - 1

FORMAT_HELP = (
    "expected 64 hexadecimal digits on one line (the 32-byte key; 'python -m geopid.mavlink.signing keygen PATH' "
    "writes one) or PX4's 40-byte mavlink-signing-key.bin (32-byte key + uint64 timestamp)"
)


class KeyFileError(ValueError):
    """A key file that cannot be used; the message names the file and the expected format."""


@dataclass(frozen=True)
class SigningKey:
    """A MAVLink 2 signing secret.

    Attributes:
        secret: the 32-byte key.
        source: where it came from (a path, or ``"passphrase"``), for messages.
        timestamp: a signing timestamp we must not go below (PX4's file), else 0.
        warnings: remarks worth showing (e.g. the file is readable by others).
    """

    secret: bytes
    source: str = ""
    timestamp: int = 0
    warnings: tuple[str, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.secret, bytes) or len(self.secret) != KEY_LEN:
            raise ValueError(f"a MAVLink signing key is {KEY_LEN} bytes")

    @property
    def fingerprint(self) -> str:
        """First 8 hex digits of SHA-256(key): tells keys apart in logs without showing them."""
        return hashlib.sha256(self.secret).hexdigest()[:8]

    def __repr__(self) -> str:  # never print the secret
        return f"SigningKey(source={self.source!r}, fingerprint={self.fingerprint})"


def key_from_passphrase(passphrase: str) -> SigningKey:
    """``SHA-256(passphrase)``, the MAVProxy / QGroundControl convention."""
    if not passphrase:
        raise ValueError("empty passphrase")
    return SigningKey(hashlib.sha256(passphrase.encode("utf-8")).digest(), "passphrase")


def parse_key(data: bytes, source: str = "<data>") -> SigningKey:
    """The key in ``data`` (the content of a key file, module docstring); raises :class:`KeyFileError`."""
    timestamp = 0
    if len(data) == PX4_FILE_LEN and not _is_text(data):
        secret = bytes(data[:KEY_LEN])
        timestamp = int.from_bytes(data[KEY_LEN:], "little") & TIMESTAMP_MAX
    else:
        secret = _parse_hex(data, source)
    if secret == bytes(KEY_LEN):
        raise KeyFileError(
            f"{source}: the all-zero key means 'signing disabled' in MAVLink; use a real key "
            "('python -m geopid.mavlink.signing keygen PATH')"
        )
    return SigningKey(secret, source, timestamp)


def _is_text(data: bytes) -> bool:
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        return False
    return all(c in string.printable for c in text)


def _parse_hex(data: bytes, source: str) -> bytes:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise KeyFileError(
            f"{source}: not a MAVLink signing key file ({len(data)} bytes of binary); {FORMAT_HELP}"
        ) from None
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if len(lines) != 1:
        what = "no key line" if not lines else f"{len(lines)} non-comment lines"
        raise KeyFileError(f"{source}: not a MAVLink signing key file ({what}); {FORMAT_HELP}")
    line = lines[0]
    if len(line) != 2 * KEY_LEN or any(c not in string.hexdigits for c in line):
        bad = next((c for c in line if c not in string.hexdigits), None)
        detail = f"{len(line)} characters" + (f", {bad!r} is not a hex digit" if bad is not None else "")
        raise KeyFileError(f"{source}: not a MAVLink signing key file ({detail}); {FORMAT_HELP}")
    return bytes.fromhex(line)


def load_key(path: str | os.PathLike[str]) -> SigningKey:
    """Read and validate a key file; raises :class:`KeyFileError` (message names the file)."""
    p = Path(path)
    try:
        if p.is_dir():
            raise KeyFileError(f"{p}: is a directory, not a key file; {FORMAT_HELP}")
        data = p.read_bytes()
        mode = p.stat().st_mode
    except KeyFileError:
        raise
    except OSError as exc:
        raise KeyFileError(f"{p}: cannot read the key file: {exc.strerror or exc}") from None
    if len(data) > 4096:
        raise KeyFileError(f"{p}: not a MAVLink signing key file ({len(data)} bytes); {FORMAT_HELP}")
    key = parse_key(data, str(p))
    warnings: tuple[str, ...] = ()
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        warnings = (f"{p} is readable by other users (mode {stat.S_IMODE(mode):o}); chmod 600 it",)
    return SigningKey(key.secret, key.source, key.timestamp, warnings)


def write_key(path: str | os.PathLike[str], key: SigningKey, comment: str = "") -> Path:
    """Write ``key`` as a hex key file with mode 0600 (refuses to overwrite)."""
    p = Path(path)
    text = "".join(f"# {ln}\n" for ln in comment.splitlines()) + key.secret.hex() + "\n"
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return p


def random_key() -> SigningKey:
    return SigningKey(secrets.token_bytes(KEY_LEN), "random")


def timestamp_now(wall: float | None = None) -> int:
    """The MAVLink signing timestamp of wall time ``wall`` (Unix s; default now)."""
    t = time.time() if wall is None else wall
    return max(0, min(TIMESTAMP_MAX, int((t - EPOCH_2015) * TIMESTAMP_UNITS_PER_S)))
