"""Work split over forked processes: the same results, in order, as in one
process; a process's exception raised in the caller."""

from __future__ import annotations

import os

import numpy as np
import pytest

from fabshell.core.forked import MIN_PER_PROCESS, map_ranges
from fabshell.errors import InspectionError


def _squares_and_pids(shared, lo: int, hi: int):
    return [(int(v) ** 2, os.getpid()) for v in shared[lo:hi]]


def _fails_at(shared, lo: int, hi: int):
    if lo <= shared < hi:
        raise InspectionError(f"item {shared} cannot be read")
    return hi - lo


def test_ranges_come_back_in_order_from_other_processes():
    n = 10 * MIN_PER_PROCESS + 3
    values = np.arange(n) * 3
    done = []
    parts = map_ranges(_squares_and_pids, values, n, 2, progress=done.append)
    got = [v for part in parts for v, _ in part]
    assert got == [int(v) ** 2 for v in values]
    pids = {p for part in parts for _, p in part}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    assert done == sorted(done) and done[-1] == n
    # one process, or too little work for two: here, the same results
    one = map_ranges(_squares_and_pids, values, n, 1)
    assert [v for part in one for v, _ in part] == got
    assert {p for part in one for _, p in part} == {os.getpid()}
    few = map_ranges(_squares_and_pids, values[:5], 5, 2)
    assert {p for part in few for _, p in part} == {os.getpid()}


def test_an_exception_in_a_process_is_raised_with_its_message():
    with pytest.raises(InspectionError, match="item 37 cannot be read"):
        map_ranges(_fails_at, 37, 100, 2)
