"""Giving freed memory back to the operating system.

OCCT's STEP, IGES and 3dm writers allocate hundreds of kB per solid through
``malloc`` and free it when they finish, but glibc keeps the freed pages in
the process's heap: after the 12,288 solids of a vault's assembly files a
package's process stayed at 1.9 GB resident where 0.4 GB were in use
(measured 2026-12-25), and every process forked after that (the molds' DXF
and STEP files, ``inspect``'s checks) carried its share of them.
``malloc_trim(0)`` hands those pages back.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache


@cache
def _malloc_trim():
    """glibc's ``malloc_trim``, or None (another C library: nothing to do)."""
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


def release_freed_memory() -> bool:
    """Return the heap's free pages to the operating system (glibc's
    ``malloc_trim(0)``); True when it released any.  A no-op without glibc."""
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False
