"""companion.memory: freed heap goes back to the OS between flights (issue 9 soak)."""

from __future__ import annotations

import psutil

from companion.memory import _malloc_trim, release_free_heap


def test_fragmented_heap_is_returned_to_the_os():
    """Many small blocks freed out of order leave pages glibc keeps; trimming returns them."""
    assert _malloc_trim() is not None  # the CI machines are glibc Linux
    proc = psutil.Process()
    release_free_heap()
    base = proc.memory_info().rss
    # ~200 MB of small objects (below the mmap threshold, so they live in the arena);
    # keep every 64th alive so that the arena cannot simply shrink from its top.
    blocks = [bytearray(4000) for _ in range(50_000)]
    keep = blocks[::64]
    del blocks
    held = proc.memory_info().rss
    assert held - base > 50e6, "the test must first leave freed pages in the heap"
    assert release_free_heap() is True
    after = proc.memory_info().rss
    assert after < held - 0.5 * (held - base), (base, held, after)
    assert len(keep) == 782  # the survivors are intact
    assert all(len(b) == 4000 for b in keep)
