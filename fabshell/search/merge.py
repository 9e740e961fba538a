"""The merge search (:class:`MergeSearch`): its strategy is in :mod:`fabshell.search`
and docs/search.md.

:class:`MergeSearch` is the search's state and its loop: the start (the
orbits, a warm start), the rounds of batches and the final pass
(``merge_loop``), the path's bookkeeping (``PathBook`` through ``InBook``
attributes).  What it offers, how it tries, its later paths, the final pass's
order and how it ends are mixins, one module each: :mod:`.candidates`,
:mod:`.attempts`, :mod:`.paths`, :mod:`.final_pass`, :mod:`.established`;
its tuning constants are :class:`~fabshell.search.tuning.SearchTuning`.

``merge_loop`` is ~130 lines: the rounds and the final pass are one loop
because a final-pass merge kept may send the search back to the rounds (or
on with the pass, ``chain_final_pass``), and both read and write the same
batch size, streak and reach.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from ..core.assignment import Assignment
from ..core.mesh import QuadMesh
from ..core.progress import call, with_budget
from ..elements.metrics import Metrics, VertexMetrics
from ..errors import InputError, format_ids
from ..optim import CongruenceProblem, OptimizeOptions
from ..params import BevelMode, RunParameters
from ..shape.surface import DesignSurface
from ..shape.symmetry import Symmetry
from .attempts import Attempts
from .candidates import CandidateOrder
from .established import Conclusion
from .evaluator import ShellEvaluator
from .final_pass import FinalPass
from .journal import Journal, search_fingerprint
from .paths import Paths
from .state import (
    InBook,
    PathBook,
    SearchRecord,
    SearchResult,
    SearchState,
    Stop,
    WarmStart,
)
from .streams import Streams
from .targets import give_up_limits, internal_tolerances
from .tuning import SearchTuning


class MergeSearch(CandidateOrder, Attempts, Streams, FinalPass, Paths, Conclusion):
    """Runs the search on a planarized, exactly symmetric mesh."""

    def __init__(
        self,
        mesh: QuadMesh,
        design: DesignSurface,
        sym: Symmetry,
        params: RunParameters,
        progress=None,
        options: OptimizeOptions | None = None,
        tuning: SearchTuning | None = None,
        mirror_symmetric: bool | None = None,
        local: bool = False,
    ):
        self.mesh = mesh
        self.design = design
        self.sym = sym
        self.params = params
        self.progress = progress
        self.tol = internal_tolerances(params)
        self.tuning = tuning or SearchTuning()
        self.opt = options or OptimizeOptions(
            algorithm="none",
            lm_iterations=15,
            lsq_rounds=6,
            max_seconds=60.0,
            w_similarity=params.w_similarity,
            w_approximation=params.w_approximation,
            w_facing=params.w_facing,
            give_up_limits=give_up_limits(params, self.tol),
            give_up_schedule=self.tuning.give_up_schedule,
        )
        has_mirror = bool(sym.mirror_orbit.size and sym.mirror_orbit[0] >= 0)
        # Keep the shell mirror-symmetric: merges go in mirror pairs, and the
        # optimizer moves vertices only in the fully symmetric subspace.
        self.mirror = has_mirror if mirror_symmetric is None else (mirror_symmetric and has_mirror)
        local = local or bool(params.local_merges)
        self.evaluator = ShellEvaluator(mesh, design, sym, params, self.tol, self.mirror, local)
        self.records: list[SearchRecord] = []
        self.workers = params.search_workers
        self._pool = None
        # groups -> (state, note, future): attempts run ahead (_run_ahead), not yet read
        self._ahead: dict = {}
        self._orbit_sets_of = None  # (orbit labels, orbits of each set) of the last state
        self._set_shapes_of = None  # (state, its set shapes): the last state's
        self._pair_keys_of = (None, {})  # (orbit labels, (set a, set b) -> pair key)
        # (seed, path): candidate orders perturbed for the search's later paths; None: shape order
        self.order_noise: tuple[int, int] | None = None
        # the path's bookkeeping (single merges with the guarded least squares, the
        # final pass's reach, failed pairs, ...); each path starts its own (_merge)
        self.book = PathBook(bool(params.guarded_merges), self.tuning.verify_neighbors)
        self.t0 = time.perf_counter()
        self.deadline = Stop(float("inf"))
        # optimized attempts whose results this process has read (its own and its
        # workers'): what ``max_attempts`` counts
        self.attempts_read = 0
        # the last states kept (newest last, any path): the answers the pipeline steps
        # back to when the final state's package, measured on its set-back solids,
        # misses a tolerance the search's estimate met (SearchResult.earlier)
        self.kept_states: deque[SearchState] = deque(maxlen=self.tuning.kept_states)
        # the attempts read, in order (a resumed search replays an earlier one's)
        self.journal: Journal | None = None
        e = mesh.edges
        mid = 0.5 * (mesh.vertices[e[:, 0]] + mesh.vertices[e[:, 1]])
        self._chord_points = len(mid)
        del mid

    def __getstate__(self) -> dict:
        """What a Dask worker gets (:mod:`fabshell.search.dask_pool`): the search
        without its pool, its progress reporter, its attempts in flight and its
        records (a worker keeps only those of the attempt it runs)."""
        state = self.__dict__.copy()
        state.update(_pool=None, progress=None, _ahead={}, records=[], journal=None)
        return state

    # ----------------------------------------------------------- plumbing
    def problem(
        self, a: Assignment, st: SearchState, lab: np.ndarray, merged_sets=None
    ) -> CongruenceProblem:
        """The evaluator's problem with this search's optimizer options."""
        return self.evaluator.problem(a, st, lab, self.opt, merged_sets)

    def _record(
        self,
        k,
        feasible,
        metrics: Metrics | VertexMetrics | None,
        t,
        merges,
        note,
        worst=None,
        missed_most=None,
    ):
        """Append an attempt's record; ``missed_most`` only without ``metrics``
        (an attempt not measured), else the measured metric missed by the most."""
        self.records.append(
            SearchRecord(
                int(k),
                bool(feasible),
                metrics.values() if metrics else {},
                float(t),
                int(merges),
                note,
                {key: float(v) for key, v in (worst or {}).items()},
                time.perf_counter() - self.t0,
                metrics.most_missed() if metrics else missed_most,
            )
        )

    # --------------------------------------------------------------- run
    def state_from_warm_start(self, w: WarmStart) -> SearchState:
        """The search state of a face-level answer; :class:`InputError` naming the start
        and what does not fit.

        Every set must be a union of symmetry orbits with one correspondence per
        orbit (the answers of this search are), and the mesh must be this one.
        """
        s, mesh = self.sym, self.mesh

        def refuse(why: str) -> InputError:
            return InputError(f"cannot start the search from {w.source}: {why}")

        if w.vertices.shape != mesh.vertices.shape or len(w.labels) != mesh.n_faces:
            raise refuse(
                f"it has {len(w.labels)} faces and {len(w.vertices)} vertices, this shell "
                f"{mesh.n_faces} and {mesh.n_vertices}"
            )
        if w.faces is not None and not np.array_equal(w.faces, mesh.faces):
            raise refuse("it was made on another mesh (its faces differ from this shell's)")
        labels = np.unique(w.labels, return_inverse=True)[1]
        k = int(labels.max()) + 1
        if w.slot_bevels.shape != (k, 4):
            raise refuse(f"{k} sets but bevels for {len(w.slot_bevels)}")
        rep = s.orbit_rep
        lab = labels[rep]
        perm = (w.perm[rep] - s.face_shift[rep][:, None]) % 4
        a = self.evaluator.assignment(lab, perm)
        bad = np.flatnonzero((a.labels != labels) | np.any(a.perm != w.perm, axis=1))
        if bad.size:
            raise refuse(
                f"faces {format_ids(bad)} are not in the set (or not in the vertex order) of "
                "their symmetry orbit; a warm start needs an answer of this search"
            )
        x = np.asarray(w.vertices, float).copy()
        return SearchState(lab, perm, x, np.asarray(w.slot_bevels, float).copy())

    def initial_state(self) -> SearchState:
        n = self.sym.n_orbits
        lab = np.arange(n)
        perm = np.tile(np.arange(4), (n, 1))
        a = self.evaluator.assignment(lab, perm)
        st0 = SearchState(lab, perm, self.mesh.vertices.copy(), np.zeros((n, 4)))
        prob = self.problem(a, st0, lab)
        z = prob.initial_z()
        bisectors = prob.slot_bevels(z).copy()  # facing 0 on exact orbits
        bevels = self.evaluator.start_bevels(prob, self.mesh.vertices, a, bisectors)
        return SearchState(lab, perm, self.mesh.vertices.copy(), bevels)

    def run(
        self,
        max_seconds: float | None = None,
        start: WarmStart | None = None,
        resume: Journal | None = None,
    ) -> SearchResult:
        """The search (:meth:`_run`).  ``resume``: the journal of an earlier search
        of this shell with these parameters (:func:`~fabshell.search.journal.read_journal`),
        e.g. one cut by a smaller ``max_attempts``: its attempts are replayed
        (:mod:`fabshell.search.journal`) and the search goes on from where it
        stopped, with the answer a search given this budget from the start gives.
        :class:`InputError` when the journal is of another shell or parameters."""
        fingerprint = search_fingerprint(self.mesh, self.params, start)
        if resume is not None:
            resume.check(fingerprint)
        self.journal = Journal(fingerprint, resume.entries if resume is not None else None)
        self.journal.source = resume.source if resume is not None else ""
        if resume is not None:
            call(
                self.progress,
                f"k search: resuming the search of {resume.source} ({len(resume.entries)} "
                "attempts: the failed ones replayed, the kept ones optimized again)",
            )
        plain = self.progress  # _run adds the budget to its lines
        try:
            result = self._run(max_seconds, start)
            if resume is not None:
                s = self.journal.summary()
                gone = s["departed_at"]
                call(
                    self.progress,
                    f"k search: {s['replayed_failed']} attempts replayed, {s['recomputed_kept']} "
                    "kept ones optimized again"
                    + (
                        f"; the search left the journal at its attempt {gone + 1} (from there "
                        "it optimized every attempt)"
                        if gone is not None
                        else ""
                    ),
                )
            return result
        finally:
            self.progress = plain
            self.close_workers()

    def _run(self, max_seconds: float | None, start: WarmStart | None) -> SearchResult:
        """The search within ``max_seconds`` (default: the parameters' budget).

        ``start``: an earlier answer (e.g. the package of a run at stricter
        tolerances).  When it meets these tolerances the search is a portfolio
        of two: it merges from the orbits for half the budget (a looser
        tolerance often allows a quite different, much smaller partition:
        c1-512 gets 17 sets at 10 mm from the orbits but only 32 merging on
        from its 3 mm answer), then goes on from whichever is smaller, the
        orbits' search so far or the start; so it never ends above the start's k.
        """
        budget = self.params.max_seconds if max_seconds is None else max_seconds
        max_attempts = int(self.params.max_attempts) or None
        # perf_counter is the system's monotonic clock: worker processes share it
        t_start = self.t0 = time.perf_counter()
        self.deadline = Stop(t_start + budget, max_attempts)
        self.attempts_read = 0
        self.kept_states.clear()
        self.progress = with_budget(
            self.progress, t_start, budget, max_attempts, lambda: self.attempts_read
        )
        st = self.initial_state()
        t = time.perf_counter()
        a0 = self.evaluator.assignment(st.orbit_label, st.orbit_perm)
        m0, _ = self.evaluator.measure(st.x, a0, st.slot_bevels)
        self._record(st.k, m0.feasible, m0, time.perf_counter() - t, 0, "symmetry orbits")
        call(self.progress, f"k search: {st.k} symmetry orbits, feasible={m0.feasible}")
        if not m0.feasible:  # cannot happen for an exactly symmetric mesh; try to repair
            new, _, _ = self.read_attempt(st, [], "orbits optimized")
            st = new if new is not None else st
        self.warm_start = None
        warm = None
        if start is not None:
            t = time.perf_counter()
            ws = self.state_from_warm_start(start)
            aw = self.evaluator.assignment(ws.orbit_label, ws.orbit_perm)
            mw, _ = self.evaluator.measure(ws.x, aw, ws.slot_bevels)
            note = f"warm start from {start.source}"
            if not mw.feasible:
                note += f" (fails: {', '.join(mw.failing())}; merging from the orbits only)"
            self._record(ws.k, mw.feasible, mw, time.perf_counter() - t, 0, note)
            call(self.progress, f"k search: {note}, k = {ws.k}")
            if mw.feasible and ws.k < st.k:
                warm, warm_metrics = ws, mw
                self.warm_start = {"source": start.source, "k": ws.k, "used": False}
        origin = f"the {self.sym.n_orbits} symmetry orbits (k = N/g)"
        orbits_state = st
        # with several paths each stops at its first final pass; the best one's
        # passes widen once the paths are done (_later_paths)
        first_only = self.params.search_paths > 1
        if warm is None:
            st, rounds, out_of_time = self._merge(st, first_pass_only=first_only)
        else:
            switch_at = Stop(
                t_start + self.tuning.warm_start_share * budget,
                None if max_attempts is None else int(self.tuning.warm_start_share * max_attempts),
            )
            st, rounds, out_of_time = self._merge(
                st, switch=(switch_at, warm.k), first_pass_only=first_only
            )
            if st.k > warm.k:
                orbits_k = st.k
                self._record(
                    warm.k,
                    True,
                    warm_metrics,
                    0.0,
                    0,
                    f"continuing from the warm start (the search from the orbits stood at "
                    f"k = {orbits_k})",
                )
                call(self.progress, f"k search: continuing from the warm start, k = {warm.k}")
                st, more, out_of_time = self._merge(warm, first_pass_only=first_only)
                rounds += more
                self.warm_start.update(used=True, orbits_k=orbits_k)
                origin = (
                    f"the warm start ({start.source}, k = {warm.k}; the search from the orbits "
                    f"had reached k = {orbits_k})"
                )
        st, rounds, out_of_time, paths = self._later_paths(
            orbits_state, st, rounds, out_of_time, t_start
        )
        return self._conclude(st, rounds, out_of_time, paths, origin, budget, max_attempts, t_start)

    @property
    def mode(self) -> BevelMode:
        return self.evaluator.mode

    @property
    def ref_area(self) -> np.ndarray:
        """``(f,)`` the planar faces' areas, m^2 (the collapse guard's reference)."""
        return self.evaluator.ref_area

    # the current path's bookkeeping, read and written as attributes (PathBook)
    failed = InBook("failed")
    tries = InBook("tries")
    missed_by = InBook("missed_by")
    near_miss = InBook("near_miss")
    heavy_failed = InBook("heavy_failed")
    other_failed = InBook("other_failed")
    whole_failed = InBook("whole_failed")
    version = InBook("version")
    pass_complete = InBook("pass_complete")
    pass_complete_k = InBook("pass_complete_k")
    reach = InBook("reach")
    carried_version = InBook("carried_version")
    heavy_found_last = InBook("heavy_found_last")
    guarded = InBook("guarded")

    def _merge(
        self,
        st: SearchState,
        switch: tuple[float, int] | None = None,
        first_pass_only: bool = False,
        guarded: bool | None = None,
    ):
        """Merge from ``st`` until no candidate is left or the deadline; returns
        ``(state, rounds, out_of_time)``.  ``switch = (time, k)``: stop early once
        ``time`` has passed with the state still above ``k``.  ``first_pass_only``:
        stop once a final pass (each set with its 2 nearest) is complete (each
        path of several).  ``guarded``: the path's least squares for single
        merges (default: the current path's)."""
        # a fresh bookkeeping for this path (an ended path keeps its own book);
        # the rounds skip every pair that has failed once (``candidates(st,
        # self.failed)``), so their ``max_tries`` filter never binds; the final
        # pass retries a pair on each newer geometry (PathBook)
        self.book = PathBook(
            self.guarded if guarded is None else guarded, self.tuning.verify_neighbors
        )
        return self.merge_loop(st, switch, first_pass_only, verifying=False)

    def merge_loop(self, st: SearchState, switch, first_pass_only: bool, verifying: bool):
        """:meth:`_merge`'s rounds and final passes, on the bookkeeping as it is
        (:attr:`book`).  ``verifying``: begin with the final passes (to
        widen those of a search that stopped at ``st``)."""
        batch = max(2, st.k // 8)
        rounds = 0
        streak = 0  # failed attempts since the last success
        out_of_time = False
        while True:
            if not self.kept_states or self.kept_states[-1] is not st:
                self.kept_states.append(st)
            if self.deadline.reached(self.attempts_read):
                out_of_time = True
                break
            if switch is not None and switch[0].reached(self.attempts_read) and st.k > switch[1]:
                break
            if verifying:
                # every set with its nearest sets, alone, on this geometry: the
                # test that establishes k_min (a success continues it from the new
                # geometry)
                cands = self.candidates(st, {}, self.reach)
                carried = []
                if self.heavy_found_last and self.carried_version != self.version:
                    self.carried_version = self.version  # once per geometry
                    carried = self.carried_near_misses(st, cands)
                other = False  # the last stage: the path's other least squares
                whole = False  # with local_merges: the 2-nearest over the whole shell
                if carried:
                    todo, heavy = carried, True
                else:
                    todo = self.final_pass_order(
                        st,
                        [
                            c
                            for c in cands
                            if self.failed.get(self.pair_key(st, c), -1) != self.version
                        ],
                    )
                    heavy = not todo
                    if heavy:
                        # the near misses once more with a heavier damping, whose shorter
                        # first steps stay nearer the start (c2-3072 at k = 380: of 100
                        # final-pass merges, 95 near misses; 18 of them kept this way,
                        # none of the five others, docs/optimizer.md)
                        todo = [
                            c
                            for c in cands
                            if self.near_miss.get(key := self.pair_key(st, c), -1) == self.version
                            and self.heavy_failed.get(key, -1) != self.version
                        ]
                    if not todo and self.evaluator.local:
                        # every local attempt failed: the 2-nearest merges over the
                        # whole shell, which can relax it around a merge (near k_min
                        # the local problem loses merges it keeps, docs/search.md); a
                        # success continues the pass, with local problems again
                        todo = self._not_failed(st, self.whole_failed)
                        whole, heavy = bool(todo), False
                if not todo:
                    # when this geometry's pass at this reach was complete (seconds since
                    # the search began): at the end, the time k_min was established
                    if self.pass_complete_k != st.k:
                        self.pass_complete_k, self.pass_complete = st.k, {}
                    self.pass_complete.setdefault(self.reach, time.perf_counter() - self.t0)
                    if first_pass_only:
                        break
                    if self.reach >= st.k - 1:
                        # every pair tried, time left: the 2-nearest merges once more
                        # with the path's other least squares (the guarded one keeps
                        # merges the default loses, docs/optimizer.md); a success
                        # continues the pass
                        todo = (
                            self._not_failed(st, self.other_failed)
                            if self.tuning.other_stage
                            else []
                        )
                        if not todo:
                            break
                        other, heavy = True, False
                    else:
                        # time is left: widen the test, up to every pair of sets
                        self.reach = min(2 * self.reach, st.k - 1)
                        call(
                            self.progress,
                            f"k search: k = {st.k}, final pass widened to each set with its "
                            f"{self.reach} nearest",
                        )
                        continue
                stop = self.deadline
                if switch is not None and st.k > switch[1]:  # not yet switch[0] (loop top)
                    stop = stop.earlier(switch[0])
                new, _ = self.attempt_stream(
                    st,
                    todo,
                    f"final pass ({self.tuning.verify_neighbors if other else self.reach} nearest)"
                    + (", earlier near misses first" if carried else "")
                    + (", heavier damping" if heavy else "")
                    + (f", {self._other_lsq} least squares" if other else "")
                    + (", whole shell" if whole else ""),
                    stop,
                    mu0=self.tuning.near_miss_mu0 if heavy else None,
                    guarded=(not self.guarded) if other else None,
                    whole=whole,
                )
                if new is None:
                    continue
                self.heavy_found_last = heavy
                # a success continues the pass from the new geometry (not the batches:
                # chain_final_pass)
                st, verifying, streak, batch = new, self.tuning.chain_final_pass, 0, 2
                self.reach = self.tuning.verify_neighbors
                continue
            cands = [
                c
                for c in self.candidates(st, self.failed)
                if self.tries.get(self.pair_key(st, c), 0) < self.tuning.max_tries
            ]
            if not cands:
                verifying = True
                continue
            rounds += 1
            groups = self.disjoint_groups(st, cands, batch)
            n = sum(len(g) for g in groups)
            call(self.progress, f"k search: k = {st.k}, round {rounds}: {n} merges")
            if len(groups) == 1:
                # single merges: stream the next candidates (through the workers, if
                # any), up to the first feasible one or the end of the streak; the
                # same attempts in the same order with one worker or many
                new, bad = self.attempt_stream(
                    st,
                    cands[: self.tuning.max_streak - streak],
                    f"round {rounds}, single merges"
                    + (" side by side" if self.workers > 1 else ""),
                    self.deadline,
                    resolve=True,
                    ahead=self.workers,
                )
                st, ok, bad = (st, 0, bad) if new is None else (new, 1, 0)
            else:
                st, ok, bad = self.try_groups(st, groups, f"round {rounds}")
            if ok == 0 and bad == 0:  # nothing could be tried: do not offer these again
                for grp in groups:
                    self._fail(st, grp[0])
                bad = len(groups)
            if ok:
                self.heavy_found_last = False
            streak = 0 if ok else streak + bad
            batch = min(2 * batch, max(2, st.k // 2)) if bad == 0 else max(1, ok)
            if streak >= self.tuning.max_streak:
                verifying = True
        return st, rounds, out_of_time
