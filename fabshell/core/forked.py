"""Independent pieces of work (one file per mold, one boolean per pair) split over
forked processes.

A large package has tens of thousands of molds and contacts; each is written or
checked alone, so ``workers`` processes do the work in about ``1/workers`` of the
time.  The processes are forked: they inherit ``shared`` (a manifest, OCCT shapes)
instead of being sent it, and only each range's bounds and result cross between
processes.  Results come back in range order, so what is written or measured does
not depend on the number of processes.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

_SHARED: Any = None  # what the forked processes inherit (set before the fork)
MIN_PER_PROCESS = 8  # fewer items a process than this: the fork costs more than it saves


def _run_range(fn: Callable, lo: int, hi: int):
    return fn(_SHARED, lo, hi)


def map_ranges(
    fn: Callable[[Any, int, int], Any],
    shared: Any,
    n: int,
    workers: int,
    progress: Callable[[int], None] | None = None,
    chunks_per_worker: int = 8,
) -> list:
    """``[fn(shared, lo, hi), ...]`` over consecutive ranges ``[lo, hi)`` covering
    ``range(n)``, in range order, run in ``workers`` forked processes (in this one
    when ``workers <= 1`` or there is too little work).  ``fn`` must be a module-level
    function (it is sent by name); an exception in a process is raised here.
    ``progress(done)`` is called with the items done as ranges complete."""
    global _SHARED
    workers = max(1, min(int(workers), n // MIN_PER_PROCESS))
    step = max(1, -(-n // (workers * chunks_per_worker)))
    bounds = [(lo, min(n, lo + step)) for lo in range(0, n, step)]
    if workers <= 1 or os.name != "posix":
        out = []
        for lo, hi in bounds:
            out.append(fn(shared, lo, hi))
            if progress is not None:
                progress(hi)
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from .memory import release_freed_memory

    # the processes inherit this one's pages: not the ones it has freed
    release_freed_memory()
    _SHARED = shared
    try:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
            futures = [pool.submit(_run_range, fn, lo, hi) for lo, hi in bounds]
            out, done = [], 0
            for (lo, hi), f in zip(bounds, futures, strict=True):
                out.append(f.result())
                done += hi - lo
                if progress is not None:
                    progress(done)
            return out
    finally:
        _SHARED = None
