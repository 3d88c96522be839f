"""Give the freed heap back to the operating system between flights (long-lived daemon).

Why: the one-hour soak (``scripts/soak.py``, issue 9) saw the daemon's resident set
grow 6 % over the first ~35 flights and then stay flat, while the Python heap that
``tracemalloc`` traces (numpy buffers included) stayed flat at about 1.3 MB. The growth
was glibc's allocator keeping freed, fragmented arena pages (one arena per thread: the
reader, heartbeat and console threads each have their own), not a leak. ``malloc_trim(0)``
after a full collection returns those pages; with it the same soak's RSS stayed within
0.5 % (docs/reliability.md, "Soak").

Only on glibc (Linux). Elsewhere (musl, macOS) :func:`release_free_heap` does the
collection and reports that nothing was trimmed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import sys
from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def _malloc_trim() -> Any | None:
    """glibc's ``int malloc_trim(size_t pad)``, or None where there is none."""
    if not sys.platform.startswith("linux"):
        return None
    name = ctypes.util.find_library("c") or "libc.so.6"
    try:
        fn = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None
    fn.argtypes = [ctypes.c_size_t]
    fn.restype = ctypes.c_int
    return fn


def release_free_heap() -> bool:
    """Collect garbage, then return free heap pages to the OS (glibc ``malloc_trim(0)``).

    Costs a few milliseconds: call it between flights, never in the control loop.

    Returns:
        True if the allocator released memory, False if it had none to release or the
        platform has no ``malloc_trim``.
    """
    gc.collect()
    fn = _malloc_trim()
    return bool(fn(0)) if fn is not None else False
