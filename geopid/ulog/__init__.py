"""ULog flight logs written from the ULog file format specification (no PX4 code).

PX4-Autopilot ``docs/en/dev_log/ulog_file_format.md`` is the specification; PX4's logger
(``src/modules/logger/logger.cpp``, ``log_writer_file.cpp``, ``messages.h``) the reference for
what a real log holds. pyulog (a test dependency) reads what is written here.

* :mod:`geopid.ulog.format`: :class:`Topic`/:class:`Field`, a message format defined once, laid
  out as PX4 lays out its structs, with its format text and precompiled ``struct``;
* :mod:`geopid.ulog.topics`: PX4 v1.15 topics a flight log carries and the simulator's own;
* :mod:`geopid.ulog.messages`: one encoder per ULog message type;
* :mod:`geopid.ulog.writer`: :class:`ULogWriter`, the synchronous file writer;
* :mod:`geopid.ulog.threaded`: :class:`ThreadedULogWriter`, the bounded, dropping, background writer;
* :mod:`geopid.ulog.names`: PX4's ``YYYY-MM-DD/HH_MM_SS.ulg`` names;
* :mod:`geopid.ulog.session`: :func:`open_log`, directory to running writer in one call.

Imports neither ``companion`` nor ``sim_bridge``.
"""

from geopid.ulog.errors import ULogError
from geopid.ulog.format import Field, Topic
from geopid.ulog.session import open_log
from geopid.ulog.threaded import ThreadedULogWriter, ULogStats
from geopid.ulog.writer import ULogWriter

__all__ = ["Field", "ThreadedULogWriter", "Topic", "ULogError", "ULogStats", "ULogWriter", "open_log"]
