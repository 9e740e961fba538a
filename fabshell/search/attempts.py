"""Trying merges (a mixin of :class:`~fabshell.search.merge.MergeSearch`).

:meth:`Attempts.attempt` optimizes one state with some sets merged and measures
it; :meth:`Attempts.read_attempt` reads one in this process through the
search's journal; batches of merges are split where they fail, their groups
run ahead in the workers while the parent optimizes (single merges in order
are :mod:`fabshell.search.streams`); every read counts against
``max_attempts``.

``attempt`` is ~140 lines: one attempt's steps (the merged labels, the
start, the problem, the optimizer options of its kind, the optimization,
the bevels, the measure) share a dozen locals, in order.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..core.assignment import Assignment
from ..core.progress import call
from ..optim import (
    CongruenceProblem,
    optimize,
)
from .evaluator import ShellEvaluator
from .journal import JournalEntry, attempt_key, state_digest
from .state import (
    SearchRecord,
    SearchState,
)
from .workers import _attempt_in_worker, _batch_in_worker


class Attempts:
    """Attempts of merges: one, a list in order, or streamed through the workers."""

    # ----------------------------------------------------------- attempts
    def attempt(
        self,
        st: SearchState,
        pairs,
        note: str,
        thorough: bool = False,
        give_up: bool = False,
        mu0: float | None = None,
        guarded: bool | None = None,
        whole: bool = False,
        deadline_s: float | None = None,
    ):
        """Merge ``pairs`` and optimize from ``st``; returns (new state or None, metrics, result).

        ``thorough``: a larger least-squares budget and no early give-up.
        ``give_up``: stop the least squares early on a point far from every
        tolerance (``give_up_schedule``); for single merges only: a failed batch
        is split where its optimized point has violations (:meth:`implicated`),
        which needs the point optimized to the end (on c2-3072, batches given up
        after three steps had violations everywhere, and the split kept one merge
        where the full optimization let it keep 42).

        ``mu0``: the least squares' first damping, if not the options' (the
        heavier damping of the final pass's second try of its near misses).

        ``guarded`` (default: the path's :attr:`guarded`): a single merge
        (``give_up``) is optimized with the guarded least squares: steep rows
        beyond the surface, planarity and facing targets
        (``OptimizeOptions.lsq_wall`` = :attr:`GUARD_WALL`), and the point of
        least excess within the reported tolerances returned when the last one
        misses them (``return_within``).  Whether it is kept is decided by the
        measure of its solids, as always.

        ``whole``: the whole shell's problem even with ``local_merges`` (the final
        pass's whole-shell stage).

        ``deadline_s``: the search's deadline (``time.perf_counter()`` of this
        process, whose clock it is on): the least squares stops there, between
        its trial steps too (a batch of a 49,152-face shell took one 345 s step
        past a 600 s budget).

        The metrics returned: None for an attempt given up (not measured) or
        with degenerate elements, the :class:`VertexMetrics` for one whose
        vertices already fail (its solids are not built), else the
        :class:`Metrics` of its solids.
        """
        self.attempts_read += 1
        self.fresh_projection_starts()
        t = time.perf_counter()
        lab, perm = self.merged_state(st, pairs)
        a = self.evaluator.assignment(lab, perm)
        merged = {int(lab[c.orbit_a]) for c in pairs}
        prob = self.problem(a, st, lab, None if thorough or whole else merged)
        if thorough:
            prob.opt = replace(
                self.opt,
                lm_iterations=40,
                lsq_rounds=10,
                stall_iterations=4,
                give_up_schedule=(),
            )
        elif not give_up:
            prob.opt = replace(self.opt, give_up_schedule=())
        elif self.guarded if guarded is None else guarded:
            prob.opt = replace(prob.opt, lsq_wall=self.tuning.guard_wall, return_within=True)
        if mu0 is not None:
            prob.opt = replace(prob.opt, lm_mu0=mu0, lm_carry_mu=True)
        if deadline_s is not None:
            prob.opt = replace(prob.opt, deadline_s=deadline_s)
        if self.params.max_attempts or (deadline_s is not None and not pairs):
            # No clock but the search's own deadline.  With an attempt budget the
            # answer must not depend on the machine's speed, and the single
            # attempt's safety limit (60 s) is a clock: at 49,152 faces one
            # least-squares step of a batch took longer than that.  And the
            # orbits' repair (a shell not exactly symmetric), which every later
            # attempt starts from: a 49,152-face vault's took 14 steps and ~55 s
            # on one machine and was kept, and on another was cut by the limit
            # after 68 s, unconverged, and every merge after it failed (the
            # package stayed at k = N).  The steps' limits still bound an attempt.
            prob.opt = replace(prob.opt, max_seconds=float("inf"))
        z0 = prob.initial_z()
        prefix = f"k search: trying {a.k} molds ({note.strip() or 'attempt'}): "
        res = optimize(
            prob, z0, None if self.progress is None else (lambda m: self.progress(prefix + m))
        )
        if res.gave_up:
            # Given up: every point the least squares reached missed a reported
            # tolerance by more than the schedule allows, so the attempt is
            # infeasible without building and measuring its solids (a measure
            # was half the time of an attempt given up after 3 steps, c2-768);
            # of 532 given-up attempts measured in the seventh round none was
            # kept, the minimax bevels included.
            limits = dict(self.opt.give_up_limits)
            over = {b: res.worst[b] / lim for b, lim in limits.items() if b in res.worst}
            self._record(
                a.k,
                False,
                None,
                time.perf_counter() - t,
                len(pairs),
                note + f" ({res.gave_up}; not measured)",
                res.worst,
                max(over, key=over.get) if over else None,
            )
            return None, None, (prob, res, a)
        if res.returned_within:
            note += " (guarded: its point within the tolerances)"
        bevels = res.bevels
        # a local attempt's measure builds only what it changed (search.delta)
        start = st if merged and self.evaluator.local and not (thorough or whole) else None
        vm, vertex_part = self.evaluator.measure_vertices(res.vertices, start)
        if vm.failing():
            # Fails a tolerance on the vertices alone (surface, planarity, or
            # degenerate faces), which no bevel changes: infeasible without
            # building its solids (the solids, the second set of them with the
            # minimax bevels of unfolding, and the LP were 0.5 s of a 1.1 s
            # attempt at c2-3072).  The record keeps the vertex metrics.
            why = vm.failing() + [f"optimizer {k}" for k, v in res.worst.items() if v > 1.0]
            self._record(
                a.k,
                False,
                vm,
                time.perf_counter() - t,
                len(pairs),
                note + f" (fails: {', '.join(why)}; solids not built)",
                res.worst,
            )
            return None, vm, (prob, res, a)
        try:
            metrics, bevels = self.evaluator.measure_unfolded(
                prob, res.vertices, a, bevels, vertex_part
            )
        except np.linalg.LinAlgError:  # the failed geometry has degenerate elements
            metrics = None
        ok = ShellEvaluator.keeps(metrics, res.worst)
        if not ok and metrics is not None and self.evaluator.bevels_may_rescue(metrics, res.worst):
            m_lp, b_lp = self.evaluator.minimax_rescue(prob, res.vertices, a, vertex_part)
            if m_lp is not None and ShellEvaluator.keeps(m_lp, res.worst):
                metrics, bevels, ok = m_lp, b_lp, True
                note += " (minimax bevels)"
            else:  # the bearing all they miss: turn the bevels for it (bearing_rescue)
                for m_s, b_s in ((m_lp, b_lp), (metrics, bevels)):
                    if m_s is not None and m_s.failing() == ["joints_bearing"]:
                        m_b, b_b = self.evaluator.bearing_rescue(res.vertices, a, b_s, vertex_part)
                        if m_b is not None and ShellEvaluator.keeps(m_b, res.worst):
                            metrics, bevels, ok = m_b, b_b, True
                            note += " (bearing bevels)"
                        break
        V = self.evaluator.elements(res.vertices, a, bevels) if ok else None
        stuck = self.evaluator.untrimmable(res.vertices, a, bevels, st, V) if ok else 0
        # elements meeting at a node that no corner trim parts: the package would
        # fail joints_overlap (c2-3072 after 1,000 attempts: 16 pairs, 14.7 mm)
        stuck_note = [f"joints_overlap ({stuck} node pairs no corner trim parts)"] if stuck else []
        ok = ok and not stuck
        # contacts the package's setbacks would leave short of the bearing
        short = self.evaluator.short_bearings(res.vertices, a, bevels, st, V) if ok else 0
        if short:
            stuck_note.append(f"joints_bearing ({short} contacts short once set back)")
        ok = ok and not short
        if metrics is None:
            self.records.append(
                SearchRecord(
                    a.k,
                    False,
                    {f"optimizer_worst_{k}": v for k, v in res.worst.items()},
                    time.perf_counter() - t,
                    len(pairs),
                    note + " (degenerate elements)",
                    at_s=time.perf_counter() - self.t0,
                )
            )
        else:
            why = (
                ""
                if ok
                else " (fails: "
                + ", ".join(
                    metrics.failing()
                    + stuck_note
                    + [f"optimizer {k}" for k, v in res.worst.items() if v > 1.0]
                )
                + ")"
            )
            self._record(
                a.k, ok, metrics, time.perf_counter() - t, len(pairs), note + why, res.worst
            )
        if ok:
            new = SearchState(lab, perm, res.vertices, bevels)
            self.evaluator.carry(new)
            return new, metrics, (prob, res, a)
        return None, metrics, (prob, res, a)

    def read_attempt(
        self,
        st: SearchState,
        pairs,
        note: str,
        give_up: bool = False,
        mu0: float | None = None,
        guarded: bool | None = None,
        batch: bool = False,
        whole: bool = False,
    ) -> tuple[SearchState | None, list, tuple | None]:
        """One attempt read in this process, through the search's journal
        (:mod:`fabshell.search.journal`): ``(new state or None, its records, the
        indices into pairs that a failed batch found violated, or None)``.

        When resuming, an attempt the journal has next and that failed is answered
        from it (not optimized); a kept one is optimized again and checked against
        it.  ``batch``: a failed result's violated merges are needed
        (:meth:`implicated`).  The other arguments are :meth:`attempt`'s."""
        j = self.journal
        lsq = self.guarded if guarded is None else guarded
        key = attempt_key(st, pairs, give_up, mu0, lsq, whole)
        entry = j.take(key) if j is not None else None
        if entry is not None and entry.kept is None:
            self.attempts_read += 1
            self.records.extend(entry.records)
            j.replayed += 1
            j.add(entry)
            return None, list(entry.records), entry.implicated
        n0 = len(self.records)
        new, _, info = self.attempt(
            st,
            pairs,
            note,
            give_up=give_up,
            mu0=mu0,
            guarded=guarded,
            whole=whole,
            deadline_s=self.deadline.clock_s,
        )
        bad = None
        if new is None and batch:
            bad = tuple(sorted(self.implicated(st, *info, pairs)))
        if j is not None:
            if entry is not None:
                j.confirm_kept(entry, new)
            self._journal_add(key, new, self.records[n0:], bad)
        return new, self.records[n0:], bad

    def _journal_add(self, key: str, new, records, implicated=None) -> None:
        if self.journal is not None:
            kept = None if new is None else state_digest(new)
            self.journal.add(JournalEntry(key, kept, tuple(records), implicated))

    def implicated(
        self, st: SearchState, prob: CongruenceProblem, res, a: Assignment, pairs
    ) -> set[int]:
        """Indices into ``pairs`` whose merged set holds (or touches) a violation."""
        viol = prob.scaled_violations(res.z)
        bad_faces = np.zeros(prob.N, bool)
        F = prob.F
        if "congruence" in viol:
            bad_faces[F[viol["congruence"].reshape(len(F), 6).max(axis=1) > 1]] = True
        for key in ("planarity", "volume", "area"):
            if key in viol:
                bad_faces[F[viol[key] > 1]] = True
        if "facing" in viol and len(prob.C):
            cb = prob.C[viol["facing"] > 1]
            bad_faces[prob.pairs[cb, 0]] = True
            bad_faces[prob.pairs[cb, 2]] = True
        if "surface" in viol:
            vb = np.zeros(prob.n, bool)
            vb[prob.T[viol["surface"] > 1]] = True
            bad_faces |= vb[self.mesh.faces].any(axis=1)
        bad_sets = set(np.unique(a.labels[bad_faces]).tolist())
        # the merged set of pair i carries a's new label: map through the face labels
        out = set()
        for i, (_, oa, _, _, _) in enumerate(pairs):
            f = self.sym.orbit_rep[oa]
            if int(a.labels[f]) in bad_sets:
                out.add(i)
        return out

    def fresh_projection_starts(self) -> None:
        """Forget the closest-point queries' warm starts: each attempt's first
        projections start afresh (on the height field from each vertex's x, y;
        on a curve from a sampled parameter), its later ones from its own earlier
        answers.  An attempt's last bits depend on where its projections start
        (the iterations converge to round-off from anywhere near), so an attempt
        gives the same result to the last bit in this process or in any worker,
        whatever ran before it there: the search's answer does not depend on the
        number of workers (measured with tests/guard_search.py: c2-192's 577
        attempts 14.6 s, were 14.3 s with warm starts; c2-768's 5,500 234 s, were 279 s)."""
        self.design.restore_warm_starts({})

    def try_groups(self, st: SearchState, groups: list, note: str):
        """Merge ``groups`` (each a pair and its mirror image); on failure drop the groups
        with violations, else bisect.  Returns ``(state, accepted, failed)`` counts."""
        try:
            return self._try_groups_from(st, groups, note)
        finally:
            for *_, future in self._ahead.values():  # not needed: dropped unread
                future.cancel()
            self._ahead = {}

    def _try_groups_from(self, st: SearchState, groups: list, note: str):
        groups = self._resolve_groups(st, groups)
        if not groups or self.deadline.reached(self.attempts_read):
            return st, 0, 0
        flat = [g for grp in groups for g in grp]
        ahead = self._ahead_of(st, groups)
        bad_flat = None
        if ahead is not None:
            # tried in a worker while the batch it came from was optimized
            ahead_note, future = ahead
            new, recs, *more = future.result()
            self.attempts_read += 1
            bad_flat = tuple(sorted(more[0])) if more and more[0] is not None else None
            recs = [
                replace(rec, note=rec.note.replace(ahead_note, note + ", run ahead", 1))
                for rec in recs
            ]
            self.records.extend(recs)
            key = attempt_key(st, flat, len(groups) == 1, None, self.guarded)
            self._journal_add(key, new, recs, bad_flat)
        else:
            if self.workers > 1 and len(groups) in (2, 3):
                h = len(groups) // 2
                for half in (groups[:h], groups[h:]):
                    if len(half) == 1:
                        self._run_ahead(st, half, note)
            elif self.workers > 1 and len(groups) >= 4 and not self._ahead:
                # the first half of its bisection, on the core the batch leaves idle
                self._run_ahead(st, groups[: len(groups) // 2], note)
            new, _, bad_flat = self.read_attempt(
                st, flat, note, give_up=len(groups) == 1, batch=len(groups) > 1
            )
        if new is not None:
            self.version += 1
            call(self.progress, f"k search: k = {new.k} feasible")
            return new, len(groups), 0
        if len(groups) == 1:
            self._outcome(st, groups[0], None, self.records[-1], None)
            return st, 0, 1
        starts = np.cumsum([0] + [len(g) for g in groups])
        bad = [
            i
            for i in range(len(groups))
            if any(j in bad_flat for j in range(starts[i], starts[i + 1]))
        ]
        if 0 < len(bad) < len(groups):
            keep = [g for i, g in enumerate(groups) if i not in bad]
            st2, ok, nf = self._try_groups_from(st, keep, note + ", without the violated sets")
            for i in bad:  # try them again once on the new geometry
                self._fail(st, groups[i][0])
            return st2, ok, nf + len(bad)
        h = len(groups) // 2
        st1, ok1, f1 = self._try_groups_from(st, groups[:h], note + ", first half")
        st2, ok2, f2 = self._try_groups_from(st1, groups[h:], note + ", second half")
        return st2, ok1 + ok2, f1 + f2

    def _run_ahead(self, st: SearchState, groups: list, note: str) -> None:
        """Start the attempt of ``groups`` (one group, or a batch of them) from ``st``
        in a worker, ahead of need.

        A failed batch goes on with part of itself from the same geometry (the
        first half of its bisection, or the groups without violations), which
        the parent would otherwise optimize after the batch while the workers
        wait.  A batch of two or three groups runs each single group of its
        halves ahead; a larger one its first half, unless an earlier run-ahead
        of the same round is still unread (the parent and one worker keep both
        cores busy; an attempt cannot be stopped once started).  That condition
        is on the search's own state, not on the clock (whether a worker is
        still busy), so which attempts are read from a worker, and so the
        result to the last bit, does not depend on timing.  The same attempt, so the same
        path: :meth:`_try_groups_from` reads it where it would have made it,
        and drops it unread where the path goes elsewhere."""
        key = repr(groups)
        if self.journal is not None and self.journal.replaying:
            return  # resuming: the journal answers, in this process
        if key not in self._ahead:
            ahead_note = f"{note}, ahead"
            pool = self._worker_pool()
            if len(groups) == 1:
                future = pool.submit(
                    _attempt_in_worker, st, groups[0], ahead_note, None, self.guarded
                )
            else:
                future = pool.submit(_batch_in_worker, st, groups, ahead_note)
            self._ahead[key] = (st, ahead_note, future)

    def _ahead_of(self, st: SearchState, groups: list):
        """``(note, future)`` of the attempt of ``groups`` from this very ``st`` run
        ahead (no longer unread once asked for), or None."""
        entry = self._ahead.get(repr(groups))
        if entry is None or entry[0] is not st:
            return None
        del self._ahead[repr(groups)]
        return entry[1:]
