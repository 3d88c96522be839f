"""The one exception class of :mod:`geopid.ulog`."""

from __future__ import annotations


class ULogError(Exception):
    """A ULog file cannot be created or written, or a definition is invalid.

    Raised at open (unwritable directory, full disk, a name that already exists),
    for a definition that breaks the ULog specification (a field name, a message
    too long for the 16-bit size), and by the synchronous :class:`~geopid.ulog.writer.ULogWriter`
    on a failed write. The threaded writer never raises it in the producer: a
    failure there becomes a logged warning and a counted stop.
    """
