"""``ThreadedULogWriter``: ULog off the producer's hot path, with a bounded queue that drops.

The producer (the vehicle's physics loop) encodes a sample (one ``struct`` pack with the
subscription's precompiled struct of :class:`~geopid.ulog.writer.ULogWriter`) and appends the
bytes to a ``collections.deque``; a writer thread takes what is queued every ``flush_interval_s``
and writes it to the file as one block, so the producer never waits for the disk. No lock on
the producer's path: ``deque.append``/``popleft`` are thread-safe, and the queued byte count is
two counters each written by one side (with several producer threads the bound is approximate).
This is PX4's logger design: the logger task copies into a ring buffer, the ``log_writer_file``
thread writes it out and fsyncs about once a second (``src/modules/logger/log_writer_file.cpp``).

When the queue holds ``max_queue_bytes`` (the disk stalls), new samples are dropped and
counted; when space returns, a dropout message ('O', the gap in ms of sample time) goes before
the next sample, as PX4's ``LogWriterFile::write`` puts its dropout message first. Subscription
messages are never dropped (PX4 writes them with ``set_need_reliable_transfer(true)``), so every
data message that reaches the file has its subscription.

A failure of the file mid-flight (full disk, removed medium) stops the logging: a warning is
logged once, :attr:`ThreadedULogWriter.failed` is set, and every later sample counts as
dropped; the producer never gets an exception from it. The file keeps what was written before,
whole messages up to the failed write.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from geopid.ulog import messages as m
from geopid.ulog.errors import ULogError
from geopid.ulog.format import Topic
from geopid.ulog.writer import NotSubscribedError, ULogWriter

log = logging.getLogger(__name__)

DEFAULT_QUEUE_BYTES: Final = 4 * 1024 * 1024  # ~20 s of a stalled disk at 10 topics x 250 Hz (~180 KiB/s)
DEFAULT_FLUSH_INTERVAL_S: Final = 0.05
DEFAULT_FSYNC_INTERVAL_S: Final = 1.0  # log_writer_file.cpp: fsync when "now - last_fsync > 1_s"


@dataclass(frozen=True)
class ULogStats:
    """What a threaded writer did: ``messages`` accepted into the queue, samples ``dropped``
    (queue full, stopped or closed), ``dropouts`` (runs of drops, each marked in the file),
    ``bytes_written`` to the file, ``failed`` and the failure's ``error``."""

    path: Path
    messages: int
    dropped: int
    dropouts: int
    bytes_written: int
    failed: bool
    error: str | None


class ThreadedULogWriter:
    """The data section of ``writer`` (its definitions done) written by a background thread.

    Construction ends the definitions and flushes them (:class:`ULogError` if that fails, so an
    open-time failure is raised to the caller there), then starts the thread. From then on use
    only this object: :meth:`write`, :meth:`log`, :meth:`parameter_changed`, :meth:`add_info`
    never block on the disk and never raise for a file failure; they return ``False`` when the
    message was dropped. :meth:`close` drains the queue and closes the file.

    Encoding errors (a topic without a format, the wrong number of values) are the caller's bug
    and raise :class:`ULogError` at once. Dropout bookkeeping assumes one producer thread, and
    :meth:`close` is called from it (or after it stopped).
    """

    def __init__(
        self,
        writer: ULogWriter,
        *,
        max_queue_bytes: int = DEFAULT_QUEUE_BYTES,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        fsync_interval_s: float | None = DEFAULT_FSYNC_INTERVAL_S,
    ) -> None:
        writer.begin_data()
        self._w = writer
        self.path = writer.path
        self._subs0 = writer.subscriptions0  # the writer's dict (shared, not copied): one lookup per sample
        self._limit = max_queue_bytes
        self._flush_interval = flush_interval_s
        self._fsync_interval = fsync_interval_s
        self._q: deque[bytes] = deque()
        self._in_bytes = 0  # written by producers only
        self._out_bytes = 0  # written by the writer thread only
        self._wake = threading.Event()
        self._close_lock = threading.Lock()
        self._closing = False
        self._stopped = False  # failed or closed: every message is dropped
        self._drop_start_us: int | None = None
        self._last_us = writer.start_timestamp_us
        self.messages = 0
        self.dropped = 0
        self.dropouts = 0
        self.failed = False
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name=f"ulog-writer:{writer.path.name}", daemon=True)
        self._thread.start()

    # -- producer side ---------------------------------------------------------------------------

    def write(self, topic: Topic, timestamp_us: int, values: Sequence[Any], multi_id: int = 0) -> bool:
        """Queue one sample (``values`` after the timestamp, as ``topic.value_names``); ``False`` if dropped."""
        packer = self._subs0.get(topic) if multi_id == 0 else None
        if packer is None or self._stopped:
            return self._write_slow(topic, timestamp_us, values, multi_id)
        try:
            msg = packer(timestamp_us, *values)
        except struct.error as e:
            raise ULogError(f"{topic.name}: bad sample ({e}); values are {', '.join(topic.value_names)}") from None
        n = len(msg)
        if self._in_bytes - self._out_bytes + n > self._limit:
            return self._drop(timestamp_us)
        if self._drop_start_us is not None:
            self._end_dropout(timestamp_us)
        self._q.append(msg)
        self._in_bytes += n
        self.messages += 1
        self._last_us = timestamp_us
        return True

    def log(self, level: int, timestamp_us: int, text: str, tag: int | None = None) -> bool:
        """Queue a logged string: ``level`` 0 EMERG .. 7 DEBUG (MAVLink severities), optional ``tag`` ('C')."""
        if self._stopped:
            return self._drop(timestamp_us)
        return self._put(self._w.encode_log(level, timestamp_us, text, tag), timestamp_us)

    def parameter_changed(self, name: str, value: int | float) -> bool:
        """Queue a parameter's new value."""
        if self._stopped:
            return self._drop(None)
        return self._put(self._w.encode_parameter_change(name, value), None)

    def add_info(self, key: str, value: str | int | float | bytes, ctype: str | None = None) -> bool:
        """Queue an information message in the data section."""
        if self._stopped:
            return self._drop(None)
        return self._put(m.info(key, value, ctype), None)

    def stats(self) -> ULogStats:
        return ULogStats(
            self.path, self.messages, self.dropped, self.dropouts, self._w.bytes_written, self.failed, self.error
        )

    def close(self, timeout_s: float = 10.0) -> ULogStats:
        """Mark a pending dropout, drain the queue, stop the thread and close the file.

        Idempotent; never raises. If the thread does not finish within ``timeout_s`` (a hung
        disk), the file is left to it and a warning is logged."""
        with self._close_lock:
            if self._closing:
                return self.stats()
            if self._drop_start_us is not None and not self._stopped:
                self._q.append(m.dropout((self._last_us - self._drop_start_us) // 1000))
                self._drop_start_us = None
            self._stopped = True
            self._closing = True
        self._wake.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.warning(
                "ULog %s: the writer thread did not finish within %.1f s; the file stays open", self.path, timeout_s
            )
            return self.stats()
        try:
            self._w.close()
        except ULogError as e:
            self._fail(e)
        return self.stats()

    def __enter__(self) -> ThreadedULogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- queue -----------------------------------------------------------------------------------

    def _write_slow(self, topic: Topic, timestamp_us: int, values: Sequence[Any], multi_id: int) -> bool:
        """A stopped writer, a topic's first sample (its 'A' message, never dropped) or a multi_id > 0."""
        if self._stopped:
            return self._drop(timestamp_us)
        try:
            msg = self._w.encode(topic, timestamp_us, values, multi_id)
        except NotSubscribedError:
            sub = self._w.subscription_message(topic, multi_id)
            self._q.append(sub)  # past the limit: data without its subscription would be unreadable
            self._in_bytes += len(sub)
            msg = self._w.encode(topic, timestamp_us, values, multi_id)
        return self._put(msg, timestamp_us)

    def _put(self, msg: bytes, timestamp_us: int | None) -> bool:
        if self._stopped:
            return self._drop(timestamp_us)
        n = len(msg)
        if self._in_bytes - self._out_bytes + n > self._limit:
            return self._drop(timestamp_us)
        if timestamp_us is not None:
            self._last_us = timestamp_us
        if self._drop_start_us is not None:
            self._end_dropout(self._last_us)
        self._q.append(msg)
        self._in_bytes += n
        self.messages += 1
        return True

    def _drop(self, timestamp_us: int | None) -> bool:
        self.dropped += 1
        if self._drop_start_us is None and not self._stopped:
            self._drop_start_us = self._last_us if timestamp_us is None else timestamp_us
            self.dropouts += 1
        return False

    def _end_dropout(self, timestamp_us: int) -> None:
        """The gap, in ms of sample time, goes before the first message after it (log_writer_file.cpp)."""
        assert self._drop_start_us is not None
        msg = m.dropout((timestamp_us - self._drop_start_us) // 1000)
        self._drop_start_us = None
        self._q.append(msg)
        self._in_bytes += len(msg)

    # -- writer thread ---------------------------------------------------------------------------

    def _run(self) -> None:
        next_fsync = time.monotonic() + (self._fsync_interval or 0.0)
        q = self._q
        while True:
            self._wake.wait(self._flush_interval)
            self._wake.clear()
            last = self._closing  # read before draining: nothing is queued after closing is set
            chunk = bytearray()
            for _ in range(len(q)):
                chunk += q.popleft()
            try:
                if chunk:
                    n = len(chunk)  # write_chunk may add a sync message to it
                    self._w.write_chunk(chunk)
                    self._out_bytes += n  # counted once on disk: a stalled write keeps the queue full
                if self._fsync_interval is not None and time.monotonic() >= next_fsync:
                    self._w.fsync()
                    next_fsync = time.monotonic() + self._fsync_interval
            except ULogError as e:
                self._fail(e)
                return
            if last:
                return

    def _fail(self, e: ULogError) -> None:
        first = not self.failed
        self.failed = True
        self.error = str(e)
        self._stopped = True
        self._q.clear()
        if first:
            log.warning("ULog logging stopped: %s (the file keeps what was written; the flight goes on)", e)
