"""The search's later paths (``search_paths`` > 1; a mixin of :class:`~fabshell.search.merge.MergeSearch`).

Each later path starts again from the orbits with its own bookkeeping, the
other least squares on path 2 and alternating after, and candidate orders
perturbed by ``SearchTuning.order_noise``; the smallest k found is kept.
"""

from __future__ import annotations

import time
from dataclasses import replace

from ..core.progress import call
from .state import (
    SearchState,
)


class Paths:
    """Further search paths from the orbits."""

    def _later_paths(
        self, orbits: SearchState, st: SearchState, rounds: int, out_of_time: bool, t_start: float
    ):
        """The search's later paths (``search_paths`` > 1).  The first path (``st``)
        and each later one stop at their first final pass (each set with its 2
        nearest); while the budget lasts, each later path merges again from the
        orbits with the candidate orders perturbed (:attr:`ORDER_NOISE`).  Then,
        with time left, the final passes of the path with the smallest k (the
        first of equals) widen as a single path's do.  Returns that path's
        ``(state, rounds, out_of_time)`` (its final-pass bookkeeping restored)
        and a summary of every path (``[]`` with one path)."""
        n_paths = int(self.params.search_paths)
        if n_paths <= 1:
            return st, rounds, out_of_time, []

        def summary(path, s, t_begin, oot):
            return {
                "path": path,
                "k": s.k,
                "began_s": round(t_begin - t_start, 3),
                "ended_s": round(time.perf_counter() - t_start, 3),
                "ended": "budget" if oot else "first final pass",
                "least_squares": "guarded" if self.guarded else "default",
                "best": False,
            }

        paths = [summary(1, st, t_start, out_of_time)]
        best = (0, st, rounds, out_of_time, self.book)
        feasible = any(r.feasible for r in self.records)  # else nothing to improve on
        for path in range(2, n_paths + 1):
            if out_of_time or not feasible or self.deadline.reached(self.attempts_read):
                break
            t_begin = time.perf_counter()
            n_rec = len(self.records)
            # even paths take the other least squares for single merges; path 2 in
            # the order of shape, the later ones in perturbed orders
            guarded = bool(self.params.guarded_merges) != (path % 2 == 0)
            self.order_noise = (int(self.params.seed), path) if path >= 3 else None
            call(
                self.progress,
                f"k search: path {path} of {n_paths}, from the orbits "
                + ("in a perturbed order" if path >= 3 else "in the order of shape")
                + (", guarded least squares" if guarded else "")
                + f" (the best so far: k = {best[1].k})",
            )
            try:
                st_p, rp, out_of_time = self._merge(orbits, first_pass_only=True, guarded=guarded)
            finally:
                self.order_noise = None
            self._label_path(n_rec, path)
            paths.append(summary(path, st_p, t_begin, out_of_time))
            # a path cut by the budget counts only if it got below the best
            if st_p.k < best[1].k:
                best = (len(paths) - 1, st_p, rp, out_of_time, self.book)
        i, st, rounds, oot_best, self.book = best
        paths[i]["best"] = True
        if not oot_best and not self.deadline.reached(self.attempts_read) and feasible:
            # time left: the best path's final passes widen (4, 8, ... nearest, every
            # pair); a success there resumes its batches
            n_rec = len(self.records)
            st, more, oot_best = self.merge_loop(st, None, False, verifying=True)
            rounds += more
            self._label_path(n_rec, i + 1)
            paths[i]["widened"] = {
                "k": st.k,
                "reach": "all" if self.reach >= st.k - 1 else self.reach,
                "ended_s": round(time.perf_counter() - t_start, 3),
            }
        return st, rounds, oot_best, paths

    def _label_path(self, first_record: int, path: int) -> None:
        """Prefix the notes of the records from ``first_record`` on with ``path N:``
        (from the second path on; the report tells the paths apart by it)."""
        if path > 1:
            self.records[first_record:] = [
                replace(r, note=f"path {path}: {r.note}") for r in self.records[first_record:]
            ]
