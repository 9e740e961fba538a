"""How a search ends: what its final pass tried, and the ``established`` text
(a mixin of :class:`~fabshell.search.merge.MergeSearch`).

``k_established`` says what the answer promises: ``k_min = k`` when every
candidate merge to k - 1 was tried from the final geometry and failed, a
bound ``k_min <= k`` when a budget stopped the search first, and why no k
met the tolerances when none did.  The counts are those of the final
geometry's pass (``SearchResult.extra["final_pass"]``).

``_conclude`` is ~115 lines: one text whose clauses follow the counts they
report, in the order a reader meets them.
"""

from __future__ import annotations

import time

from .state import (
    SearchResult,
)


class Conclusion:
    """The search's result from its final state: counts, the text, the record."""

    def _conclude(
        self,
        st,
        rounds: int,
        out_of_time: bool,
        paths: list,
        origin: str,
        budget: float,
        max_attempts: int | None,
        t_start: float,
    ) -> SearchResult:
        """The :class:`~fabshell.search.state.SearchResult` of the final state ``st``."""
        final = self.candidates(st, {}, self.reach)
        n_cand = len(final)
        n_final = sum(1 for c in final if self.failed.get(self.pair_key(st, c), -1) == self.version)
        # this geometry's near misses tried again with the heavier damping (a merge
        # tried so first, as an earlier geometry's near miss, counts when it is one here)
        n_heavy = sum(
            1
            for c in final
            if self.heavy_failed.get(key := self.pair_key(st, c), -1)
            == self.near_miss.get(key, -2)
            == self.version
        )
        misses = "the one near miss" if n_heavy == 1 else f"the {n_heavy} near misses"
        retries = [f"{misses} among them a second time, with a heavier damping"] if n_heavy else []
        # the last stage: the 2-nearest merges once more with the other least squares
        n_other = sum(self.nearest_failed(st, self.other_failed)[1])
        if n_other:
            retries.append(
                f"then the {n_other} merges of each set with its {self.tuning.verify_neighbors} "
                f"nearest once more, with the {self._other_lsq} least squares"
            )
        n_whole = sum(self.nearest_failed(st, self.whole_failed)[1])
        if n_whole:
            retries.append(
                f"the {n_whole} merges of each set with its {self.tuning.verify_neighbors} "
                "nearest once more, optimized over the whole shell (the others over the "
                "region each touches)"
            )
        again = f" ({'; '.join(retries)})" if retries else ""
        every_pair = self.reach >= st.k - 1
        reach = (
            "every pair of sets"
            if every_pair
            else f"each set with its {self.reach} nearest sets in shape"
        )
        a = self.evaluator.assignment(st.orbit_label, st.orbit_perm)
        metrics, ms = self.evaluator.measure(st.x, a, st.slot_bevels, chord=True)
        # seconds since the search began at which the final geometry's pass was
        # complete, per reach (the first: the time the search established k_min)
        passes = self.pass_complete if self.pass_complete_k == st.k else {}
        when = ""
        if passes:
            r0 = min(passes)
            scope = "every pair of sets" if r0 >= st.k - 1 else f"each set with its {r0} nearest"
            when = f"the pass of {scope} was complete {passes[r0]:.1f} s into the search"
        budget_text = (
            f"attempt budget of {max_attempts}"
            if self.deadline.attempts_reached(self.attempts_read)
            else f"time budget of {budget:.0f} s"
        )
        if not metrics.feasible:
            est = (
                f"no k met every tolerance: even one set per symmetry orbit (k = N/g = "
                f"{self.sym.n_orbits}, exactly congruent) fails {', '.join(metrics.failing())}"
                if not self.records[0].feasible
                else f"no k met every tolerance at the end (k = {st.k} fails "
                f"{', '.join(metrics.failing())})"
            )
            if out_of_time:  # the optimizer had not been given the chance to repair it
                est += f" when the {budget_text} was reached; a larger budget may find one"
        elif out_of_time:
            spent = f"{budget_text} reached"
            est = (
                f"{spent} at k = {st.k} (feasible): k_min <= {st.k}; "
                f"{n_final} of the {n_cand} candidate merges to k = {st.k - 1} ({reach}) were "
                f"tried from the final geometry{again}, all infeasible; the rest were not tried"
                + (f" ({when}, none of its merges met every tolerance)" if when else "")
            )
            if self.warm_start and self.warm_start["used"]:
                est += f" (merged on from {origin})"
        elif st.k == 1:
            est = (
                f"k_min = 1 (one mold for every element, the least possible), reached by merging "
                f"from {origin} in {rounds} rounds"
            )
        else:
            est = (
                f"k_min = {st.k}, reached by merging from {origin} "
                f"in {rounds} rounds; at k = {st.k} every one of the {n_final} candidate "
                f"merges to k = {st.k - 1} ({reach}) was tried from the final geometry{again} and "
                f"none met every tolerance ({when}; the smallest k of this search: "
                + ("no merge of two of its sets works from this geometry; " if every_pair else "")
                + "other partitions into fewer sets are not ruled out)"
            )
        if len(paths) > 1:
            best = next(p for p in paths if p["best"])
            est += (
                f"; this is path {best['path']} of the {len(paths)} search paths run (the first "
                f"in order of shape, the second in order of shape with the other least squares, "
                f"the others in perturbed orders with either in turn, each from the orbits), "
                f"k per path: {', '.join(str(p['k']) for p in paths)}"
            )
        final_pass = {
            "reach": "all" if every_pair else self.reach,
            "candidates": n_cand,
            "tried_infeasible": n_final,
            "attempts": self.attempts_read,
            "near_misses_retried_infeasible": n_heavy,
            "other_least_squares_infeasible": n_other,
            "whole_shell_infeasible": n_whole,
            "complete_at_s": {
                ("all" if r >= st.k - 1 else str(r)): round(t, 3) for r, t in passes.items()
            },
        }
        return SearchResult(
            state=st,
            assignment=a,
            molds=ms,
            metrics=metrics,
            records=list(self.records),
            established=est,
            feasible=metrics.feasible,
            seconds=time.perf_counter() - t_start,
            n_orbits=self.sym.n_orbits,
            rounds=rounds,
            extra={"final_pass": final_pass}
            | ({"warm_start": self.warm_start} if self.warm_start else {})
            | ({"paths": paths} if len(paths) > 1 else {}),
            journal=self.journal,
            earlier=tuple(
                sorted(
                    (s for s in reversed(self.kept_states) if s is not st and s.k > st.k),
                    key=lambda s: s.k,
                )
            ),
        )
