"""Log download: LOG_REQUEST_LIST, LOG_ENTRY, LOG_REQUEST_DATA, LOG_DATA, LOG_ERASE, LOG_REQUEST_END.

PX4 ``src/modules/mavlink/mavlink_log_handler.cpp`` (the 2024 rewrite, ``MavlinkLogHandler``; the
2014-2021 version where it differs is "PX4 before 1.15"), checked against MAVSDK
``src/mavsdk/plugins/log_files/log_files_impl.cpp`` and the MAVLink common.xml message texts.
The logs are the ``.ulg`` files of ``--ulog DIR`` (:attr:`Endpoint.ulog_dir
<sim_bridge.endpoint.Endpoint.ulog_dir>`), laid out as PX4's logger does:
``DIR/YYYY-MM-DD/HH_MM_SS.ulg`` (:mod:`geopid.ulog.names`).

* **Ids**: a log's id is its index, from 0 as in PX4 (``current_id`` starts at 0), in the list
  of ``DIR/*/*.ulg`` sorted by the time in the name (MAVSDK builds its list from
  ``_log_entries[0..num_logs-1]``, so the ids must be exactly 0..N-1). The list is taken when
  LOG_REQUEST_LIST arrives and kept per link, as PX4 keeps it in ``logdata.txt``, so the ids do
  not move under a download when a new flight log appears.
* **LOG_ENTRY**: one per log in ``start..end`` (``end`` clamped to the last id, 0xFFFF: all),
  with ``num_logs`` and ``last_log_num`` (the last id sent), ``size`` in bytes at listing time
  and ``time_utc`` (s since 1970) from the file name, UTC as the logger names them (a name that
  does not parse: the file's mtime, which is what PX4 reports for every file). No logs (or no
  ``--ulog``): one LOG_ENTRY with ``num_logs = 0`` (the MAVLink message text and PX4 before
  1.15; MAVSDK answers ``NO_LOGFILES`` at once instead of waiting out its timeout).
* **LOG_REQUEST_DATA** ``(id, ofs, count)``: LOG_DATA messages of 90 bytes
  (``MAVLINK_MSG_LOG_DATA_FIELD_DATA_LEN``) from ``ofs``, the last one shorter, exactly
  ``min(count, size - ofs)`` bytes (``count = 0xFFFFFFFF``: to the end); a new request replaces
  the running one, and stops a listing. ``ofs`` at or past the end (or ``count = 0``): one
  LOG_DATA with ``count = 0`` at ``ofs`` ("zero for end of log", PX4 before 1.15). An unknown id:
  no answer (PX4: "Requested log %u but we only have %u"), and the running transfer stops.
* **LOG_REQUEST_END**: stops the link's transfer or listing (PX4: state Idle).
* **LOG_ERASE**: stops every transfer and deletes every listed log (PX4 ``delete_all_logs``;
  PX4 does not refuse it while armed, nor spare the log being written, and neither do we: the
  logger keeps writing into the unlinked file, which is lost when it closes).

Answers go back on the link the request came on (PX4: one ``MavlinkLogHandler`` per
``Mavlink`` instance, sending on its channel); each link has its own state.

Never blocking the vehicle loop: the handlers only scan the directory and open a file; the
LOG_ENTRY and LOG_DATA messages go out from :meth:`LogService.poll`, which the endpoint calls
once per loop iteration, at most :data:`MESSAGES_PER_POLL` per link per call. PX4 sends from
``MavlinkReceiver::run`` every 10 ms up to ``MAX_BYTES_BURST`` (256 KiB) or while
``get_free_tx_buf()`` (a constant for UDP) has room; a Python loop that also steps the physics
cannot pack that many in one iteration (about 20 us each), so the slice is smaller and the
rate follows the loop rate (real time at 250 Hz: about 0.7 MB/s).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from pymavlink.dialects.v20 import common as mavlink2

from geopid.ulog.names import SUFFIX
from sim_bridge.link import Link
from sim_bridge.services.base import Service, handles

if TYPE_CHECKING:
    from sim_bridge.endpoint import Endpoint

M = mavlink2
log = logging.getLogger(__name__)

#: Bytes in one LOG_DATA (MAVLink ``MAVLINK_MSG_LOG_DATA_FIELD_DATA_LEN``; MAVSDK's bins).
DATA_LEN = 90
#: LOG_ENTRY or LOG_DATA messages one link sends per loop iteration (module docstring).
MESSAGES_PER_POLL = 32
#: Most logs listed: ids are uint16 and 0xFFFF means "up to the last" in LOG_REQUEST_LIST.end.
MAX_LOGS = 0xFFFF
_UINT32_MAX = 0xFFFFFFFF
_PAD = bytes(DATA_LEN)
# geopid.ulog.names: "YYYY-MM-DD" directory, "HH_MM_SS" or "HH_MM_SS_<n>" file stem.
_DAY = re.compile(r"^(\d{4})-(\d{2})-(\d{2})$")
_STEM = re.compile(r"^(\d{2})_(\d{2})_(\d{2})(?:_(\d+))?$")


@dataclass(frozen=True)
class LogFile:
    """One log as LOG_ENTRY describes it.

    Attributes:
        path: the file.
        size: bytes, when listed.
        time_utc: s since 1970 UTC, from the name (else the mtime).
    """

    path: Path
    size: int
    time_utc: int


def _name_time(path: Path) -> tuple[int, int] | None:
    """``(time_utc, same-second index)`` from ``YYYY-MM-DD/HH_MM_SS[_n].ulg``, or None."""
    day, stem = _DAY.match(path.parent.name), _STEM.match(path.stem)
    if day is None or stem is None:
        return None
    y, mo, d = map(int, day.groups())
    h, mi, sec = map(int, stem.groups()[:3])
    try:
        when = datetime(y, mo, d, h, mi, sec, tzinfo=UTC)
    except ValueError:  # 2026-13-45, 25_61_61
        return None
    return int(when.timestamp()), int(stem.group(4) or 0)


def list_logs(directory: Path | None) -> list[LogFile]:
    """The logs under ``directory`` (``*/*.ulg``, one level of day directories as PX4's
    ``create_log_list_file``), oldest first: the index in this list is the log id.

    None (no ``--ulog``), a missing or unreadable directory: no logs."""
    if directory is None:
        return []
    found: list[tuple[tuple[int, int, str], LogFile]] = []
    try:
        paths = [p for p in directory.glob("*/*" + SUFFIX) if p.parent.is_dir()]
    except OSError as err:
        log.warning("log list: cannot read %s: %s", directory, err)
        return []
    for p in paths:
        try:
            st = p.stat()
        except OSError:  # removed since the glob
            continue
        if not p.is_file():
            continue
        named = _name_time(p)
        t, index = named if named is not None else (int(st.st_mtime), 0)
        t = min(max(t, 0), _UINT32_MAX)
        found.append(((t, index, str(p)), LogFile(p, min(st.st_size, _UINT32_MAX), t)))
    found.sort(key=lambda kv: kv[0])
    return [f for _, f in found[:MAX_LOGS]]


@dataclass
class _Listing:
    next_id: int
    last_id: int


@dataclass
class _Transfer:
    log_id: int
    file: BinaryIO
    ofs: int  # next byte to send
    end: int  # one past the last byte to send

    def close(self) -> None:
        self.file.close()


class _LinkState:
    """What one link asked for: its list (taken at LOG_REQUEST_LIST) and what is being sent."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.logs: list[LogFile] | None = None
        self.listing: _Listing | None = None
        self.transfer: _Transfer | None = None

    def stop(self) -> None:
        self.listing = None
        if self.transfer is not None:
            self.transfer.close()
            self.transfer = None


class LogService(Service):
    """The log microservice (module docstring)."""

    def __init__(self, ep: Endpoint) -> None:
        super().__init__(ep)
        self._links: dict[int, _LinkState] = {}

    def _state(self, link: Link) -> _LinkState:
        st = self._links.get(id(link))
        if st is None:
            st = self._links[id(link)] = _LinkState(link)
        return st

    @property
    def busy(self) -> bool:
        """Whether a listing or a transfer is under way on some link."""
        return any(st.listing is not None or st.transfer is not None for st in self._links.values())

    # -- requests -------------------------------------------------------------------------------

    @handles(M.MAVLINK_MSG_ID_LOG_REQUEST_LIST)
    def request_list(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``handle_log_request_list``: take the list, then LOG_ENTRY ``start..end`` from :meth:`poll`."""
        if not self.ep.for_us(msg.target_system, msg.target_component):
            return
        st = self._state(link)
        st.stop()
        st.logs = list_logs(self.ep.ulog_dir)
        n = len(st.logs)
        if n == 0:
            link.send(M.MAVLink_log_entry_message(0, 0, 0, 0, 0))
            return
        last = min(int(msg.end), n - 1)
        if msg.start <= last:
            st.listing = _Listing(int(msg.start), last)

    @handles(M.MAVLINK_MSG_ID_LOG_REQUEST_DATA)
    def request_data(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``handle_log_request_data``: LOG_DATA ``ofs .. ofs+count`` of log ``id`` from :meth:`poll`."""
        if not self.ep.for_us(msg.target_system, msg.target_component):
            return
        st = self._state(link)
        st.stop()
        if st.logs is None:  # PX4 ignores data requests before a list; the list is well defined anyway
            st.logs = list_logs(self.ep.ulog_dir)
        log_id, ofs, count = int(msg.id), int(msg.ofs), int(msg.count)
        if log_id >= len(st.logs):
            log.debug("LOG_REQUEST_DATA for log %d: there are %d", log_id, len(st.logs))
            return
        entry = st.logs[log_id]
        end = min(entry.size, ofs + count)
        if ofs >= end:
            link.send(M.MAVLink_log_data_message(log_id, ofs, 0, _PAD))
            return
        try:
            # Unbuffered: each slice reads what is on disk now (a log being written, or cut short).
            f = entry.path.open("rb", buffering=0)  # open across loop iterations; _LinkState.stop() closes it
        except OSError as err:
            log.warning("log %d (%s) cannot be read: %s", log_id, entry.path, err)
            link.send(M.MAVLink_log_data_message(log_id, ofs, 0, _PAD))
            return
        st.transfer = _Transfer(log_id, f, ofs, end)

    @handles(M.MAVLINK_MSG_ID_LOG_REQUEST_END)
    def request_end(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``handle_log_request_end``: stop sending (the list stays)."""
        if self.ep.for_us(msg.target_system, msg.target_component):
            self._state(link).stop()

    @handles(M.MAVLINK_MSG_ID_LOG_ERASE)
    def erase(self, msg: mavlink2.MAVLink_message, link: Link) -> None:
        """PX4 ``handle_log_erase``: stop everything, delete every log (and the day directories left empty)."""
        if not self.ep.for_us(msg.target_system, msg.target_component):
            return
        for st in self._links.values():
            st.stop()
            st.logs = None
        logs = list_logs(self.ep.ulog_dir)
        removed = 0
        for entry in logs:
            try:
                entry.path.unlink()
                removed += 1
            except OSError as err:
                log.warning("LOG_ERASE: cannot remove %s: %s", entry.path, err)
        for day in {entry.path.parent for entry in logs}:
            try:
                day.rmdir()
            except OSError:  # not empty (other files): leave it
                pass
        log.info(
            "LOG_ERASE from %d/%d: %d of %d logs removed",
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            removed,
            len(logs),
        )

    # -- sending, a slice per loop iteration ----------------------------------------------------------

    def poll(self) -> None:
        """Send the next slice of every link's listing or transfer (called once per loop iteration)."""
        for st in self._links.values():
            try:
                if st.listing is not None:
                    self._send_entries(st)
                elif st.transfer is not None:
                    self._send_data(st)
            except Exception as err:  # a file that vanished, or a bug: this transfer ends, the vehicle goes on
                st.stop()
                self.ep.handler_failed("LOG_DATA", st.link, err)

    def _send_entries(self, st: _LinkState) -> None:
        ls, logs = st.listing, st.logs
        assert ls is not None and logs is not None
        for _ in range(MESSAGES_PER_POLL):
            e = logs[ls.next_id]
            st.link.send(M.MAVLink_log_entry_message(ls.next_id, len(logs), ls.last_id, e.time_utc, e.size))
            if ls.next_id >= ls.last_id:
                st.listing = None
                return
            ls.next_id += 1

    def _send_data(self, st: _LinkState) -> None:
        tr = st.transfer
        assert tr is not None
        want = min(tr.end - tr.ofs, MESSAGES_PER_POLL * DATA_LEN)
        tr.file.seek(tr.ofs)
        data = tr.file.read(want)
        for k in range(0, max(len(data), 1), DATA_LEN):  # nothing read: one empty LOG_DATA (end of log)
            chunk = data[k : k + DATA_LEN]
            st.link.send(M.MAVLink_log_data_message(tr.log_id, tr.ofs, len(chunk), chunk.ljust(DATA_LEN, b"\0")))
            tr.ofs += len(chunk)
        if len(data) < want or tr.ofs >= tr.end:  # done, or the file is shorter than listed (PX4: read < 90)
            st.stop()
