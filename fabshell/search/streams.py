"""Single merges tried in order (a mixin of :class:`~fabshell.search.merge.MergeSearch`):
one by one in this process, or streamed through the worker processes (or a
Dask cluster) a few ahead of the one read, the first kept one in candidate
order winning, and their bookkeeping (how far each missed, which failed).
When resuming, the journal answers first, in this process
(:mod:`fabshell.search.journal`).
"""

from __future__ import annotations

from ..core.progress import call
from . import workers
from .journal import attempt_key
from .state import SearchRecord, SearchState, Stop
from .workers import _attempt_in_worker


class Streams:
    """Single merges in candidate order: in this process or through the workers."""

    def attempt_each(
        self,
        st: SearchState,
        groups: list,
        note: str,
        mu0: float | None = None,
        guarded: bool | None = None,
        whole: bool = False,
    ) -> SearchState | None:
        """Try each merge group (a pair and its mirror image) alone from ``st`` in this
        process, in order, up to the first feasible one; the infeasible ones are
        marked failed.  (Several processes: :meth:`attempt_stream`.)"""
        for grp in groups:
            new, _, _ = self.read_attempt(
                st, grp, note, give_up=True, mu0=mu0, guarded=guarded, whole=whole
            )
            self._outcome(st, grp, new, self.records[-1], mu0, guarded, whole)
            if new is not None:
                self.version += 1
                call(self.progress, f"k search: k = {new.k} feasible")
                return new
        return None

    def _outcome(
        self, st: SearchState, grp: list, new, rec: SearchRecord, mu0, guarded=None, whole=False
    ) -> None:
        """Book a single merge's attempt from ``st``: how far it missed, and when it
        failed, that it did (with the default damping; a near miss, measured and
        failed, is offered to the heavier damping's pass), or, with ``mu0``, that the
        heavier damping failed too, or, with ``guarded`` other than the path's, that
        the other least squares failed too, or, with ``whole``, that the whole
        shell's problem failed too."""
        key = self.pair_key(st, grp[0])
        if whole:
            if new is None:
                self.whole_failed[key] = self.version
            return
        if guarded is not None and guarded != self.guarded:
            if new is None:
                self.other_failed[key] = self.version
            return
        if mu0 is not None:
            if new is None:
                self.heavy_failed[key] = self.version
            return
        self.missed_by[key] = self._missed(new, rec)
        if new is None:
            self._fail(st, grp[0])
            if "surface_deviation_m" in rec.metrics:  # measured: not given up
                self.near_miss[key] = self.version

    def attempt_stream(
        self,
        st: SearchState,
        cands: list,
        note: str,
        stop: Stop,
        resolve: bool = False,
        ahead: int | None = None,
        mu0: float | None = None,
        guarded: bool | None = None,
        whole: bool = False,
    ) -> tuple[SearchState | None, int]:
        """Try each candidate merge (with its mirror image) alone from ``st``, in order,
        until one is feasible or ``stop`` is reached; returns that state (or
        None) and how many failed before it.  ``resolve``: recompute each pair's
        correspondence for ``st`` first (as a round does); ``ahead``: attempts in
        flight (default three per worker); ``mu0``: the attempts' first damping
        (:meth:`attempt`; the near misses' pass); ``guarded``: their least squares
        (default: the path's; the other one in the final pass's last stage);
        ``whole``: the whole shell's problem with ``local_merges`` (its stage).

        The final pass, and a round's single merges: in the worker processes, a
        few attempts ahead of the one whose result is read next, so that a
        worker that finishes starts the next attempt at once (two at a time
        with a wait for the slower of each two left the cores idle a third of
        the time on c2-768).  Deterministic all the same: results are read in
        order, the first feasible one wins, the failures before it are marked
        failed, and the attempts after it are dropped unread (they would be
        tried again from the new geometry)."""

        def group(c) -> list:
            grp = self.with_mirror(st, c)
            return (self._resolve_groups(st, [grp]) or [grp])[0] if resolve else grp

        failed = 0
        lsq = self.guarded if guarded is None else guarded
        cands = list(cands)
        while cands and self.journal is not None and self.journal.replaying:
            # resuming: the failed attempts the journal has, in order, without the pool
            if stop.reached(self.attempts_read):
                return None, failed
            grp = group(cands[0])
            entry = self.journal.take(attempt_key(st, grp, True, mu0, lsq, whole))
            if entry is None:
                break
            new = self.attempt_each(st, [grp], note, mu0, guarded, whole)
            cands.pop(0)
            if new is not None:
                return new, failed
            failed += 1
        if self.workers <= 1:
            for c in cands:
                if stop.reached(self.attempts_read):
                    break
                new = self.attempt_each(st, [group(c)], note, mu0, guarded, whole)
                if new is not None:
                    return new, failed
                failed += 1
            return None, failed
        from collections import deque

        pool = self._worker_pool()
        call(self.progress, f"k search: k = {st.k}, {len(cands)} single merges, {note}")
        todo = iter(cands)
        pending: deque = deque()
        ahead = 3 * self.workers if ahead is None else ahead

        def submit() -> None:
            while len(pending) < ahead and not stop.reached(self.attempts_read + len(pending)):
                c = next(todo, None)
                if c is None:
                    return
                grp = group(c)
                pending.append(
                    (grp, pool.submit(_attempt_in_worker, st, grp, note, mu0, lsq, whole))
                )

        submit()
        winner = None
        while pending:
            if stop.attempts_reached(self.attempts_read):
                break  # the attempts after the budget are not read (the clock's are)
            grp, future = pending.popleft()
            new, recs = future.result()
            self.attempts_read += 1
            self.records.extend(recs)
            self._journal_add(attempt_key(st, grp, True, mu0, lsq, whole), new, recs)
            self._outcome(st, grp, new, recs[-1], mu0, guarded, whole)
            if new is not None:
                winner = new
                break
            failed += 1
            submit()
        for _, future in pending:  # not read: cancelled, or left to finish unread
            future.cancel()
        if winner is not None:
            self.version += 1
            call(self.progress, f"k search: k = {winner.k} feasible")
        return winner, failed

    def close_workers(self) -> None:
        """Shut the worker processes down (they are forked again when next needed)."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    @property
    def pending_run_ahead(self) -> int:
        """Groups run ahead in the workers whose results were not read yet."""
        return len(self._ahead)

    def _worker_pool(self):
        """The worker processes (forked on first use: they inherit this search), or
        with a ``scheduler`` a Dask cluster, the search sent to its workers once
        (:class:`~fabshell.search.dask_pool.DaskPool`)."""
        if self._pool is None and self.params.scheduler:
            from .dask_pool import DaskPool

            call(
                self.progress, f"k search: attempts on the Dask cluster at {self.params.scheduler}"
            )
            pool = DaskPool(self.params.scheduler, self.workers)
            pool.send(self)
            self._pool = pool
        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            workers.WORKER_SEARCH = self
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("fork"))
        return self._pool
