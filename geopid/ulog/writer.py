"""``ULogWriter``: a ULog file written from the specification, synchronously.

File structure (PX4-Autopilot ``docs/en/dev_log/ulog_file_format.md``, "ULog File Structure"):

1. header (16 bytes) and the flag-bits message ('B'), written and flushed at open, so that an
   unwritable directory or a full disk fails there, as a :class:`ULogError`;
2. definitions: formats ('F'), information ('I', 'M'), initial parameters ('P'); they end, and
   are flushed as one block, at the first data-section message ("This section ends before the
   start of the first Subscription Message or Logging message");
3. data: subscriptions ('A', one per topic at the start, as PX4's logger; another instance's
   with its first sample), data ('D'), logged strings
   ('L', 'C'), parameter changes ('P'), information, dropouts ('O'), sync ('S' every
   ``sync_interval_s``, as PX4's logger adds one every 500 ms: ``logger.cpp`` "Add sync magic").

Crash safety: messages are appended whole to a memory buffer, and the buffer goes to the file
whole, at least every ``flush_bytes`` or ``flush_interval_s`` (checked at each write), so after a
``kill -9`` the file ends with complete messages up to the last flush; a write cut inside a
message by a crash of the machine leaves a tail that readers discard (the spec's "Requirements
for Parsers": "an unfinished message should just be discarded"). PX4's file writer fsyncs about
once a second (``log_writer_file.cpp``); :meth:`ULogWriter.fsync` is there for the same.

One producer thread. For the vehicle's hot path use :class:`geopid.ulog.threaded.ThreadedULogWriter`,
which takes the encoding from here and the file work off the producer's thread.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from functools import partial
from pathlib import Path
from types import TracebackType
from typing import Any, Final

from geopid.ulog import messages as m
from geopid.ulog.errors import ULogError
from geopid.ulog.format import Topic

DEFAULT_FLUSH_BYTES: Final = 64 * 1024
DEFAULT_FLUSH_INTERVAL_S: Final = 0.2
DEFAULT_SYNC_INTERVAL_S: Final = 0.5  # logger.cpp: a sync message when "loop_time - _last_sync_time > 500_ms"

_DEFINITIONS, _DATA, _CLOSED = "definitions", "data", "closed"


class NotSubscribedError(ULogError):
    """:meth:`ULogWriter.encode` of a topic instance before its subscription message."""


def open_error(path: str | os.PathLike[str], e: OSError, doing: str = "create") -> ULogError:
    """The one wording of an open failure: path, what failed and the OS's reason."""
    return ULogError(f"cannot {doing} ULog file {os.fspath(path)}: {e.strerror or e}")


class ULogWriter:
    """A ULog file at ``path`` whose header says logging started at ``start_timestamp_us``.

    ``start_timestamp_us`` is in the log's time base (PX4: microseconds since boot; here the
    vehicle's simulated time), as are all timestamps given later. ``fd``: an already created
    descriptor for ``path`` (:func:`geopid.ulog.names.create_log_file` gives one); otherwise
    ``path`` is created or truncated.

    Definitions (:meth:`add_format`, :meth:`add_info`, :meth:`add_parameter`) come first; the
    first data-section call ends them. Raises :class:`ULogError` on any failure.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        start_timestamp_us: int,
        *,
        fd: int | None = None,
        flush_bytes: int = DEFAULT_FLUSH_BYTES,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        sync_interval_s: float = DEFAULT_SYNC_INTERVAL_S,
    ) -> None:
        self.path = Path(path)
        self.start_timestamp_us = int(start_timestamp_us)
        self.bytes_written = 0
        self._flush_bytes = flush_bytes
        self._flush_interval = flush_interval_s
        self._sync_interval = sync_interval_s
        self._state = _DEFINITIONS
        self._buf = bytearray()
        self._formats: dict[str, str] = {}  # name -> format text (one definition per name)
        self._topics: list[Topic] = []  # the subscribable formats, in the order added
        self._param_types: dict[str, str] = {}
        self._subs0: dict[Topic, partial[bytes]] = {}  # multi_id 0: the common case, one lookup
        self._subs_multi: dict[tuple[Topic, int], partial[bytes]] = {}
        self._next_msg_id = 0
        self._sub_lock = threading.Lock()
        if fd is None:
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            except OSError as e:
                raise open_error(self.path, e) from e
        self._fd = fd
        now = time.monotonic()
        self._next_flush = now + flush_interval_s
        self._next_sync = now + sync_interval_s
        try:
            self._write_all(m.file_header(self.start_timestamp_us) + m.flag_bits())  # 'B' right after the header
        except OSError as e:
            os.close(fd)
            self._state = _CLOSED
            raise open_error(self.path, e, "write") from e

    # -- definitions ---------------------------------------------------------------------------

    def add_format(self, topic: Topic) -> None:
        """The 'F' message of ``topic`` and of the formats it nests (each name once)."""
        self._require(_DEFINITIONS, "add_format")
        for t in [*topic.nested_topics(), topic]:
            known = self._formats.get(t.name)
            if known is None:
                self._formats[t.name] = t.format_text
                self._buf += m.format_message(t)
                if not t.nested:
                    self._topics.append(t)
            elif known != t.format_text:
                raise ULogError(f"format {t.name!r} defined twice with different fields")

    def add_formats(self, topics: Iterable[Topic]) -> None:
        for t in topics:
            self.add_format(t)

    def add_info(self, key: str, value: str | int | float | bytes, ctype: str | None = None) -> None:
        """An 'I' message (allowed in both sections; the definitions are "the preferred section").

        Keys PX4 writes (logger.cpp ``write_version``): ``sys_name``, ``ver_sw``, ``ver_hw``,
        ``sys_uuid`` (strings), ``ver_sw_release`` (``uint32_t`` 0xAABBCCTT), ``time_ref_utc``
        (``int32_t`` seconds of UTC offset)."""
        self._append(m.info(key, value, ctype))

    def add_info_multiple(
        self, key: str, value: str | int | float | bytes, *, continued: bool = False, ctype: str | None = None
    ) -> None:
        """An 'M' message: one of several values under ``key`` (``continued``: part of the previous one)."""
        self._append(m.info_multiple(key, value, continued=continued, ctype=ctype))

    def add_parameter(self, name: str, value: int | float) -> None:
        """An initial parameter ('P' in the definitions): ``int`` as ``int32_t``, ``float`` as ``float``."""
        self._require(_DEFINITIONS, "add_parameter (use parameter_changed in the data section)")
        ctype = m.parameter_type(value)
        self._param_types[name] = ctype
        self._buf += m.parameter(name, value, ctype)

    def add_parameters(self, params: Mapping[str, int | float]) -> None:
        for name, value in params.items():
            self.add_parameter(name, value)

    # -- data section: encoders (also used by the threaded writer) -------------------------------

    def begin_data(self) -> None:
        """End the definitions: subscribe every topic (instance 0) whose format was added, and
        flush definitions and subscriptions as one block (idempotent).

        PX4 does the same (``Logger::start_log_file``: formats, parameters, then
        ``write_all_add_logged_msg``). One block matters to readers: pyulog ends the definitions
        at the first 'A' message and seeks back over it, so a file cut inside that first message
        reads wrongly; written with the definitions in one ``write``, a process crash cannot cut it.
        """
        if self._state == _DEFINITIONS:
            self._state = _DATA
            for t in self._topics:
                self._buf += self.subscription_message(t)
            self.flush()
        self._require(_DATA, "begin_data")

    def subscription_message(self, topic: Topic, multi_id: int = 0) -> bytes:
        """Register ``topic`` instance ``multi_id`` and return its 'A' message (b"" if known)."""
        if topic.nested:
            raise ULogError(f"{topic.name!r} is a nested format; it cannot be subscribed")
        if self._formats.get(topic.name) != topic.format_text:
            raise ULogError(f"topic {topic.name!r} has no format in this log: add_format() it before the data")
        if not 0 <= multi_id <= 255:
            raise ULogError(f"multi_id {multi_id} is not a uint8_t")
        with self._sub_lock:
            if (self._subs0.get(topic) if multi_id == 0 else self._subs_multi.get((topic, multi_id))) is not None:
                return b""
            msg_id = self._next_msg_id
            if msg_id > 0xFFFF:
                raise ULogError("more than 65536 subscriptions in one log")
            self._next_msg_id += 1
            # One struct for header, msg_id and payload: a sample is one pack ("'D': Logged Data Message").
            packer = partial(m.data_struct(topic).pack, 2 + topic.payload_size, m.MSG_DATA, msg_id)
            if multi_id == 0:
                self._subs0[topic] = packer
            else:
                self._subs_multi[(topic, multi_id)] = packer
        return m.add_logged(msg_id, multi_id, topic.name)

    def encode(self, topic: Topic, timestamp_us: int, values: Sequence[Any], multi_id: int = 0) -> bytes:
        """The 'D' message of one sample of a subscribed topic (:class:`NotSubscribedError` if not).

        ``values``: the sample after the timestamp, in the order of ``topic.value_names`` (see
        :meth:`Topic.composer`). Timestamps must not decrease per topic and instance (the spec)."""
        packer = self._subs0.get(topic) if multi_id == 0 else self._subs_multi.get((topic, multi_id))
        if packer is None:
            raise NotSubscribedError(f"{topic.name} instance {multi_id} has no subscription yet")
        try:
            return packer(timestamp_us, *values)
        except struct.error as e:
            raise ULogError(f"{topic.name}: bad sample ({e}); values are {', '.join(topic.value_names)}") from None

    def encode_log(self, level: int, timestamp_us: int, text: str, tag: int | None = None) -> bytes:
        """An 'L' message (a 'C' with ``tag``): ``level`` 0 EMERG .. 7 DEBUG (MAVLink severities)."""
        if tag is None:
            return m.logged_string(level, timestamp_us, text)
        return m.logged_string_tagged(level, tag, timestamp_us, text)

    def encode_parameter_change(self, name: str, value: int | float) -> bytes:
        """A 'P' message in the data section, typed as the parameter was at the start."""
        return m.parameter(name, value, self._param_types.get(name))

    @property
    def subscriptions0(self) -> Mapping[Topic, partial[bytes]]:
        """The live map topic -> packer of instance 0 (``packer(timestamp_us, *values)`` is the
        'D' message); the threaded writer looks samples up in it directly."""
        return self._subs0

    # -- data section: synchronous writes --------------------------------------------------------

    def subscribe(self, topic: Topic, multi_id: int = 0) -> None:
        """Write the 'A' message now (:meth:`write` gives it before a topic's first sample)."""
        self.begin_data()
        self._append(self.subscription_message(topic, multi_id))

    def write(self, topic: Topic, timestamp_us: int, values: Sequence[Any], multi_id: int = 0) -> None:
        """One sample of ``topic`` (see :meth:`encode`)."""
        if self._state != _DATA:
            self.begin_data()
        try:
            msg = self.encode(topic, timestamp_us, values, multi_id)
        except NotSubscribedError:  # the first sample: its 'A' message first
            self._append(self.subscription_message(topic, multi_id))
            msg = self.encode(topic, timestamp_us, values, multi_id)
        self._append(msg)

    def log(self, level: int, timestamp_us: int, text: str, tag: int | None = None) -> None:
        """A logged string (see :meth:`encode_log`)."""
        if self._state != _DATA:
            self.begin_data()
        self._append(self.encode_log(level, timestamp_us, text, tag))

    def parameter_changed(self, name: str, value: int | float) -> None:
        """A parameter's new value (readers stamp it with the last data timestamp)."""
        self.begin_data()
        self._append(self.encode_parameter_change(name, value))

    def dropout(self, duration_ms: int) -> None:
        """Mark ``duration_ms`` of lost data."""
        self.begin_data()
        self._append(m.dropout(duration_ms))

    # -- file ------------------------------------------------------------------------------------

    def flush(self) -> None:
        """Write the buffered messages to the file (whole messages only)."""
        if self._buf:
            chunk, self._buf = self._buf, bytearray()
            self.write_chunk(chunk)
        self._next_flush = time.monotonic() + self._flush_interval

    def write_chunk(self, chunk: bytearray) -> None:
        """Write ``chunk`` (whole messages) to the file, with a sync message at its end when due."""
        if self._state == _CLOSED:
            raise ULogError(f"ULog file {self.path} is closed")
        if self._state == _DATA:
            now = time.monotonic()
            if now >= self._next_sync:
                chunk += m.sync()
                self._next_sync = now + self._sync_interval
        try:
            self._write_all(chunk)
        except OSError as e:
            raise ULogError(f"writing ULog file {self.path} failed: {e.strerror or e}") from e

    def fsync(self) -> None:
        """Ask the OS to put the written bytes on the disk (a crash of the machine keeps them)."""
        try:
            os.fsync(self._fd)
        except OSError as e:
            raise ULogError(f"fsync of ULog file {self.path} failed: {e.strerror or e}") from e

    def fileno(self) -> int:
        return self._fd

    @property
    def closed(self) -> bool:
        return self._state == _CLOSED

    def close(self) -> None:
        """Flush (definitions included, if no data came) and close; idempotent.

        The file is closed even when the last flush fails; that failure is raised afterwards."""
        if self._state == _CLOSED:
            return
        try:
            if self._state == _DEFINITIONS:
                self._state = _DATA
            self.flush()
        finally:
            self._state = _CLOSED
            os.close(self._fd)

    def __enter__(self) -> ULogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------------

    def _append(self, msg: bytes) -> None:
        self._buf += msg
        if self._state == _DATA and (len(self._buf) >= self._flush_bytes or time.monotonic() >= self._next_flush):
            self.flush()

    def _require(self, state: str, what: str) -> None:
        if self._state != state:
            raise ULogError(f"{what}: not allowed once the log is in its {self._state} section")

    def _write_all(self, data: bytes | bytearray) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            self.bytes_written += n
            view = view[n:]
