"""Log file names as PX4's logger gives them: ``DIR/YYYY-MM-DD/HH_MM_SS.ulg``.

PX4 ``src/modules/logger/logger.cpp`` ``get_log_file_name``/``create_log_dir``: with a valid
time (GPS or the real-time clock, plus ``SDLOG_UTC_OFFSET``) the directory is ``strftime("%Y-%m-%d")``
and the file ``strftime("%H_%M_%S")`` + ``.ulg`` (without one, ``sessNNN/logNNN.ulg``). Here the
time is the computer's UTC clock (``time_ref_utc`` 0), always valid.

PX4 would reuse a name within the same second; two vehicles started in the same second (parallel
tests) must not, so a taken name gets a suffix, ``HH_MM_SS_1.ulg``, ``_2``..., like PX4's
``_replayed`` suffix before ``.ulg``. The file is created with ``O_EXCL``: no check-then-create race.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Final

from geopid.ulog.errors import ULogError

SUFFIX: Final = ".ulg"
MAX_SAME_SECOND: Final = 1000


def day_directory_name(utc: datetime) -> str:
    """``YYYY-MM-DD`` of ``utc``."""
    return _as_utc(utc).strftime("%Y-%m-%d")


def log_file_name(utc: datetime, index: int = 0) -> str:
    """``HH_MM_SS.ulg`` of ``utc``; ``HH_MM_SS_<index>.ulg`` for the ``index``-th log of that second."""
    stem = _as_utc(utc).strftime("%H_%M_%S")
    return f"{stem}_{index}{SUFFIX}" if index else stem + SUFFIX


def create_log_file(directory: str | os.PathLike[str], utc: datetime | None = None) -> tuple[Path, int]:
    """Create a new, empty log file ``directory/YYYY-MM-DD/HH_MM_SS[_n].ulg`` for the time ``utc``
    (default now) and return its path and an open write descriptor.

    Creates the directories as needed. Raises :class:`ULogError` if that or the file fails (an
    unwritable directory, a path through a regular file)."""
    when = _as_utc(utc if utc is not None else datetime.now(UTC))
    day_dir = Path(directory) / day_directory_name(when)
    try:
        day_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ULogError(f"cannot create the log directory {day_dir}: {e.strerror or e}") from e
    for index in range(MAX_SAME_SECOND):
        path = day_dir / log_file_name(when, index)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            continue
        except OSError as e:
            raise ULogError(f"cannot create ULog file {path}: {e.strerror or e}") from e
        return path, fd
    raise ULogError(f"{MAX_SAME_SECOND} logs in {day_dir} for {log_file_name(when)} already")


def _as_utc(t: datetime) -> datetime:
    # A naive datetime is taken as UTC already (PX4 names by UTC plus its offset parameter).
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
