"""``open_log``: one call from a directory to a running threaded ULog writer.

The order is PX4's ``Logger::start_log_file`` (``src/modules/logger/logger.cpp``): file name
(:mod:`geopid.ulog.names`), header and flag bits, version information (``write_version``),
formats (``write_formats``), parameters (``write_parameters``); subscriptions follow with each
topic's first sample.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from datetime import datetime
from typing import Final

from geopid.ulog.errors import ULogError
from geopid.ulog.format import Topic
from geopid.ulog.names import create_log_file
from geopid.ulog.threaded import DEFAULT_QUEUE_BYTES, ThreadedULogWriter
from geopid.ulog.writer import ULogWriter

# Info keys whose type is not the default of their Python value (the spec's "Predefined
# information messages"): the release words are uint32_t 0xAABBCCTT.
INFO_TYPES: Final[Mapping[str, str]] = {
    "ver_sw_release": "uint32_t",
    "ver_os_release": "uint32_t",
    "ver_vendor_sw_release": "uint32_t",
    "sys_os_ver_release": "uint32_t",
    "time_ref_utc": "int32_t",
}


def write_definitions(
    writer: ULogWriter,
    topics: Iterable[Topic],
    info: Mapping[str, str | int | float] | None = None,
    parameters: Mapping[str, int | float] | None = None,
) -> None:
    """Info messages (typed per :data:`INFO_TYPES`), formats and initial parameters, in PX4's order."""
    for key, value in (info or {}).items():
        writer.add_info(key, value, INFO_TYPES.get(key))
    writer.add_formats(topics)
    writer.add_parameters(parameters or {})


def open_log(
    directory: str | os.PathLike[str],
    start_timestamp_us: int,
    topics: Iterable[Topic],
    *,
    info: Mapping[str, str | int | float] | None = None,
    parameters: Mapping[str, int | float] | None = None,
    utc: datetime | None = None,
    max_queue_bytes: int = DEFAULT_QUEUE_BYTES,
) -> ThreadedULogWriter:
    """A new log ``directory/YYYY-MM-DD/HH_MM_SS.ulg`` (for ``utc``, default now) with its
    definitions written and flushed, and its writer thread running.

    ``info``: e.g. ``{"sys_name": ..., "ver_sw": ..., "ver_hw": ..., "sys_uuid": ...,
    "time_ref_utc": 0}``. ``parameters``: name -> ``int`` (``int32_t``) or ``float``.
    Raises :class:`ULogError` with the path and the reason if the file cannot be made; nothing
    after this call raises for a file failure."""
    path, fd = create_log_file(directory, utc)
    writer = ULogWriter(path, start_timestamp_us, fd=fd)
    try:
        write_definitions(writer, topics, info, parameters)
        return ThreadedULogWriter(writer, max_queue_bytes=max_queue_bytes)
    except ULogError:
        try:
            writer.close()
        except ULogError:
            pass
        raise
