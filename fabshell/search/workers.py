"""The search's worker processes: each runs attempts of the search it was forked
from (:meth:`MergeSearch._worker_pool`), so the mesh, the design surface and
their caches are inherited, not pickled."""

from __future__ import annotations

from .state import SearchState

# The search whose attempts a worker process runs: set in the parent before the
# pool forks, so every worker inherits the mesh, surface and caches without pickling.
WORKER_SEARCH = None


def _attempt_in_worker(
    st: SearchState,
    pairs,
    note: str,
    mu0: float | None = None,
    guarded: bool = False,
    whole: bool = False,
):
    """One attempt in a worker: (new state or None, its records).  ``guarded``:
    the parent's path's least squares (the worker was forked before the path began);
    ``whole``: the whole shell's problem (:meth:`Attempts.attempt`)."""
    s = WORKER_SEARCH
    s.progress = None  # only the parent reports progress
    s.records = []
    new, _, _ = s.attempt(st, pairs, note, give_up=True, mu0=mu0, guarded=guarded, whole=whole)
    return new, list(s.records)


def _batch_in_worker(st: SearchState, groups: list, note: str):
    """A batch of merge groups in a worker, optimized to the end as a batch is:
    (new state or None, its records, the indices into its flat pairs that
    :meth:`MergeSearch.implicated` finds violated, or None when kept)."""
    s = WORKER_SEARCH
    s.progress = None
    s.records = []
    flat = [g for grp in groups for g in grp]
    new, _, (prob, res, a) = s.attempt(st, flat, note)
    bad_flat = None if new is not None else s.implicated(st, prob, res, a, flat)
    return new, list(s.records), bad_flat
