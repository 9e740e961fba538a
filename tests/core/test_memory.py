"""Freed heap pages are given back to the operating system (glibc)."""

from __future__ import annotations

import ctypes.util
import os

import pytest

from fabshell.core.memory import release_freed_memory


def _resident_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS")


@pytest.mark.skipif(
    not os.path.exists("/proc/self/status") or ctypes.util.find_library("c") is None,
    reason="needs Linux's /proc and a C library",
)
def test_freed_heap_pages_are_returned():
    # 4 kB blocks come from malloc's heap (not mmap); keeping every tenth leaves
    # the freed ones between kept ones, where free() cannot shrink the heap
    # from its top: only malloc_trim gives them back
    blocks = [bytearray(4096) for _ in range(120_000)]
    for b in blocks:
        b[0] = 1  # touched: resident
    kept = blocks[::10]
    del blocks
    before = _resident_mb()
    assert release_freed_memory()
    after = _resident_mb()
    assert before - after > 200, (before, after)
    assert len(kept) == 12_000
