"""ULog messages as bytes: one encoder per message type of the specification.

PX4-Autopilot ``docs/en/dev_log/ulog_file_format.md`` (section in brackets) and the structs of
``src/modules/logger/messages.h``. Every message after the 16-byte header starts with
``uint16_t msg_size`` (bytes after this 3-byte header) and ``uint8_t msg_type`` ("Definition &
Data Section Message Header"); all values are little endian.

These are pure functions; :class:`geopid.ulog.writer.ULogWriter` decides what goes where.
"""

from __future__ import annotations

import struct
from typing import Final

from geopid.ulog.errors import ULogError
from geopid.ulog.format import BASIC_TYPES, MAX_MESSAGE_SIZE, Topic

# ["Header Section"]: "ULog" 0x01 0x12 0x35, then the version byte (1) and the uint64_t start time.
FILE_MAGIC: Final = b"ULog\x01\x12\x35"
FILE_VERSION: Final = 1
HEADER_SIZE: Final = 16
# ["'S': Synchronization message"]
SYNC_MAGIC: Final = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))

MSG_FORMAT: Final = ord("F")
MSG_DATA: Final = ord("D")
MSG_INFO: Final = ord("I")
MSG_INFO_MULTIPLE: Final = ord("M")
MSG_PARAMETER: Final = ord("P")
MSG_ADD_LOGGED: Final = ord("A")
MSG_SYNC: Final = ord("S")
MSG_DROPOUT: Final = ord("O")
MSG_LOGGING: Final = ord("L")
MSG_LOGGING_TAGGED: Final = ord("C")
MSG_FLAG_BITS: Final = ord("B")

_HEADER = struct.Struct("<HB")
# ["'L': Logged String Message"]: uint8_t log_level, uint64_t timestamp, then the text.
_LOGGING = struct.Struct("<HBBQ")
# ["'C': Tagged Logged String Message"]: uint8_t log_level, uint16_t tag, uint64_t timestamp.
_LOGGING_TAGGED = struct.Struct("<HBBHQ")
# ["'A': Subscription Message"]: uint8_t multi_id, uint16_t msg_id, then the name.
_ADD_LOGGED = struct.Struct("<HBBH")
# ["'B': Flag Bits Message"]: compat_flags[8], incompat_flags[8], uint64_t appended_offsets[3].
_FLAG_BITS_SIZE: Final = 8 + 8 + 3 * 8

# Parameters are int32_t or float only (["'P': Parameter Message"]), under the type names PX4's
# logger writes (logger.cpp write_parameters: "int32_t", "float").
PARAM_INT: Final = "int32_t"
PARAM_FLOAT: Final = "float"


def _message(msg_type: int, body: bytes) -> bytes:
    if len(body) > MAX_MESSAGE_SIZE:
        raise ULogError(f"ULog message {chr(msg_type)!r} of {len(body)} bytes exceeds {MAX_MESSAGE_SIZE}")
    return _HEADER.pack(len(body), msg_type) + body


def file_header(start_timestamp_us: int) -> bytes:
    """["Header Section"]: magic, version 1, the logging start time (microseconds)."""
    return FILE_MAGIC + bytes((FILE_VERSION,)) + struct.pack("<Q", start_timestamp_us)


def flag_bits() -> bytes:
    """["'B': Flag Bits Message"], all zero: no default parameters, no appended data.

    It must be the first message after the header (pyulog checks its offset)."""
    return _message(MSG_FLAG_BITS, bytes(_FLAG_BITS_SIZE))


def format_message(topic: Topic) -> bytes:
    """["'F': Format Message"]: ``name:type field;...`` (no NUL)."""
    return _message(MSG_FORMAT, topic.format_text.encode("ascii"))


def _typed_value(key_name: str, value: str | int | float | bytes, ctype: str | None) -> tuple[str, bytes]:
    """The ``"type name"`` key and the value bytes of an info or parameter message."""
    if isinstance(value, str):
        value = value.encode("utf-8")
    if isinstance(value, bytes):
        if ctype not in (None, "char"):
            raise ULogError(f"{key_name}: a string value needs type char, not {ctype!r}")
        return f"char[{len(value)}] {key_name}", value
    if ctype is None:
        ctype = "float" if isinstance(value, float) else "int32_t"
    if ctype not in BASIC_TYPES or ctype == "char":
        raise ULogError(f"{key_name}: unsupported value type {ctype!r}")
    code = BASIC_TYPES[ctype][0]
    try:
        return f"{ctype} {key_name}", struct.pack("<" + code, value)
    except struct.error as e:
        raise ULogError(f"{key_name}: {value!r} does not fit {ctype}: {e}") from None


def _key_value(key_name: str, value: str | int | float | bytes, ctype: str | None) -> bytes:
    key, raw = _typed_value(key_name, value, ctype)
    kb = key.encode("ascii")
    if len(kb) > 255:
        raise ULogError(f"ULog key {key!r} is longer than 255 bytes")
    return bytes((len(kb),)) + kb + raw


def info(key: str, value: str | int | float | bytes, ctype: str | None = None) -> bytes:
    """["'I': Information Message"]: ``uint8_t key_len``, ``"type name"``, value.

    A ``str`` is ``char[len]`` (UTF-8); an ``int`` ``int32_t`` and a ``float`` ``float`` unless
    ``ctype`` says otherwise (``ver_sw_release`` is ``uint32_t``)."""
    return _message(MSG_INFO, _key_value(key, value, ctype))


def info_multiple(key: str, value: str | int | float | bytes, *, continued: bool, ctype: str | None = None) -> bytes:
    """["'M': Multi Information Message"]: as :func:`info` after ``uint8_t is_continued``."""
    return _message(MSG_INFO_MULTIPLE, bytes((int(continued),)) + _key_value(key, value, ctype))


def parameter_type(value: int | float) -> str:
    """``int32_t`` for an ``int`` (and ``bool``), ``float`` for a ``float``."""
    return PARAM_FLOAT if isinstance(value, float) else PARAM_INT


def parameter(name: str, value: int | float, ctype: str | None = None) -> bytes:
    """["'P': Parameter Message"]: as :func:`info`, typed ``int32_t`` or ``float``."""
    ctype = ctype or parameter_type(value)
    if ctype not in (PARAM_INT, PARAM_FLOAT):
        raise ULogError(f"parameter {name}: type {ctype!r} is neither int32_t nor float")
    return _message(MSG_PARAMETER, _key_value(name, float(value) if ctype == PARAM_FLOAT else int(value), ctype))


def add_logged(msg_id: int, multi_id: int, name: str) -> bytes:
    """["'A': Subscription Message"]."""
    nb = name.encode("ascii")
    return _ADD_LOGGED.pack(3 + len(nb), MSG_ADD_LOGGED, multi_id, msg_id) + nb


def data_struct(topic: Topic) -> struct.Struct:
    """["'D': Logged Data Message"] for ``topic`` in one ``struct``: header, ``uint16_t msg_id``, payload.

    Packed as ``s.pack(msg_size, MSG_DATA, msg_id, timestamp, *values)``."""
    return struct.Struct("<HBH" + topic.struct.format[1:])


def logged_string(level: int, timestamp_us: int, text: str) -> bytes:
    """["'L': Logged String Message"]: the level as the ASCII digit '0' (EMERG) .. '7' (DEBUG).

    The levels are syslog's, the same numbers as MAVLink's MAV_SEVERITY (0 EMERGENCY .. 7 DEBUG);
    PX4's logger writes ``log_message.severity + '0'`` (logger.cpp)."""
    raw = _text(text, MAX_MESSAGE_SIZE - 9)
    return _LOGGING.pack(9 + len(raw), MSG_LOGGING, _level_char(level), timestamp_us) + raw


def logged_string_tagged(level: int, tag: int, timestamp_us: int, text: str) -> bytes:
    """["'C': Tagged Logged String Message"]: as :func:`logged_string` with a ``uint16_t`` tag (the source)."""
    raw = _text(text, MAX_MESSAGE_SIZE - 11)
    return _LOGGING_TAGGED.pack(11 + len(raw), MSG_LOGGING_TAGGED, _level_char(level), tag, timestamp_us) + raw


def sync() -> bytes:
    """["'S': Synchronization message"]: the 8 magic bytes a reader searches to resynchronise."""
    return _message(MSG_SYNC, SYNC_MAGIC)


def dropout(duration_ms: int) -> bytes:
    """["'O': Dropout message"]: ``uint16_t duration`` of lost data, ms (clamped to 0..65535)."""
    return _message(MSG_DROPOUT, struct.pack("<H", max(0, min(0xFFFF, int(duration_ms)))))


def _level_char(level: int) -> int:
    if not 0 <= level <= 7:
        raise ULogError(f"ULog log level {level} is not 0 (EMERG) .. 7 (DEBUG)")
    return ord("0") + level


def _text(text: str, limit: int) -> bytes:
    raw = text.encode("utf-8", errors="replace")
    if len(raw) > limit:
        raw = raw[:limit].decode("utf-8", errors="ignore").encode("utf-8")  # cut on a character boundary
    return raw
